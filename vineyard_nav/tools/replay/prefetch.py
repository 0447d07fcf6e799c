"""Run an iterator in a background thread, a few items ahead of its consumer.

Offline replay reads and fits the next frame this way while the NMPC solves the current one,
so that both cores work: numpy's large operations and the CasADi solve release the GIL. Each
side still takes its items one at a time and in order, so each one's own state (the fitter's
remembered row width, the NMPC's warm start) evolves exactly as in a sequential loop. Stages
can be chained (a Prefetcher iterating another).

Memory stays bounded (depth items waiting per stage), an exception in the thread is raised in
the consumer where the item would have come, and closing (also on an exception or Ctrl-C in
the consumer) stops the thread after the item it is on and joins it, so whatever the source
reads from (an open bag) may be closed right after.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import Generic, TypeVar

T = TypeVar("T")
POLL_SECONDS = 0.1  # how often a blocked side looks whether the other side has gone


class _End:
    """Put after the source's last item."""


class _Failure:
    """The source raised; the consumer re-raises it in order."""

    def __init__(self, error: BaseException) -> None:
        self.error = error


class Prefetcher(Generic[T]):
    """Iterate source in a daemon thread; use as a context manager and iterate it once."""

    def __init__(self, source: Iterable[T], depth: int = 2, name: str = "prefetch") -> None:
        if depth < 1:
            raise ValueError(f"depth must be at least 1, got {depth}")
        self._source = source
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._produce, name=name, daemon=True)
        self._started = False

    def __enter__(self) -> Prefetcher[T]:
        self._started = True
        self._thread.start()
        return self

    def __exit__(self, *exception: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the thread after its current item, drop what it had queued, and join it."""
        self._stop.set()
        if not self._started:
            return
        while self._thread.is_alive():
            self._drain()
            self._thread.join(POLL_SECONDS)
        self._drain()

    def _drain(self) -> None:
        try:
            while True:
                self._queue.get_nowait()
        except queue.Empty:
            pass

    def _produce(self) -> None:
        try:
            for item in self._source:
                if not self._put(item):
                    return
        except BaseException as error:  # handed to the consumer, which decides
            self._put(_Failure(error))
            return
        self._put(_End())

    def _put(self, item: object) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=POLL_SECONDS)
                return True
            except queue.Full:
                continue
        return False

    def __iter__(self) -> Iterator[T]:
        if not self._started:
            raise RuntimeError("enter the Prefetcher (with ...) before iterating it")
        while True:
            try:
                item = self._queue.get(timeout=POLL_SECONDS)
            except queue.Empty:
                # A thread that is gone adds nothing more: empty then means it was stopped.
                if self._stop.is_set() or (
                        not self._thread.is_alive() and self._queue.empty()):
                    return
                continue
            if isinstance(item, _End):
                return
            if isinstance(item, _Failure):
                raise item.error
            yield item
