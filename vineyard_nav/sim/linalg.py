"""Matrix products that stay fast next to Embree's thread pool.

OpenBLAS multithreads a product once it is large (an 848x480 ray set is), and its threads then
fight the TBB workers Open3D leaves spinning after a ray cast on a 2-core machine: one
(407k x 3) @ (3 x 3) product took 100 ms instead of 1.5 ms. Chunks below OpenBLAS's
threading threshold keep every product single-threaded.
"""

from __future__ import annotations

import numpy as np

CHUNK_ROWS = 32768


def rows_times(rows: np.ndarray, matrix: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """rows @ matrix for a tall (N, K) float32 array and a small (K, M) matrix."""
    matrix = np.ascontiguousarray(matrix, dtype=rows.dtype)
    if out is None:
        out = np.empty((len(rows), matrix.shape[1]), dtype=rows.dtype)
    for start in range(0, len(rows), CHUNK_ROWS):
        stop = start + CHUNK_ROWS
        np.matmul(rows[start:stop], matrix, out=out[start:stop])
    return out
