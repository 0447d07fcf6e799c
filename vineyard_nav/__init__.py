"""GPS-free NMPC row navigation in vineyards from one RGB-D camera (ROS 2 Jazzy).

Our matrices are small (thousands of points by 3), where a multi-threaded BLAS only adds
thread wake-ups that fight Open3D, IPOPT and the other nodes for a rover's few cores: on
2 cores a 1.5 ms product was measured at 100 ms. One BLAS thread per process unless the
user says otherwise (this must run before numpy is first imported).
"""

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")
