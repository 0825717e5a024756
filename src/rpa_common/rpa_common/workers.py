"""Worker threads that never die silently: the one home for them.

A :class:`Worker` runs ``target(stop_event)`` in a daemon thread. When ``target``
returns, the worker is done. When it raises, the exception is reported once through
``on_error(exc, restarts)`` (log it, count it in diagnostics) and the target is started
again after a back-off that doubles from ``backoff_s`` up to ``max_backoff_s`` and resets
after ``healthy_s`` of running without an error. ``max_restarts`` bounds the restarts in a
row (a run of ``healthy_s`` without an error starts the count again): past it the worker
gives up and calls ``on_give_up(exc)``, whose job is to make the process exit non-zero so
that a supervisor (systemd, the bring-up runner) respawns it.

Everything here is pure Python (no rclpy): the nodes pass callbacks that log and count.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable


class Worker:
    def __init__(self, name: str, target: Callable[[threading.Event], None], *,
                 on_error: Callable[[BaseException, int], None] | None = None,
                 on_give_up: Callable[[BaseException], None] | None = None,
                 backoff_s: float = 0.1, max_backoff_s: float = 5.0, healthy_s: float = 10.0,
                 max_restarts: int | None = None, stop: threading.Event | None = None) -> None:
        self.name = name
        self._target = target
        self._on_error = on_error
        self._on_give_up = on_give_up
        self.backoff_s = backoff_s
        self.max_backoff_s = max_backoff_s
        self.healthy_s = healthy_s
        self.max_restarts = max_restarts
        self.stop_event = stop if stop is not None else threading.Event()
        self.restarts = 0  # over the worker's life
        self.consecutive = 0  # restarts since the last healthy run
        self.errors = 0
        self.last_error = ""
        self.last_traceback = ""
        self.gave_up = False
        self.finished = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> Worker:
        self._thread.start()
        return self

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 2.0) -> None:
        self.stop_event.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    def _run(self) -> None:
        delay = self.backoff_s
        while not self.stop_event.is_set():
            started = time.monotonic()
            try:
                self._target(self.stop_event)
                self.finished = True
                return
            except BaseException as exc:  # every failure is reported, none is silent
                if self.stop_event.is_set():
                    return
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                self.last_traceback = traceback.format_exc()
                if time.monotonic() - started >= self.healthy_s:
                    delay = self.backoff_s
                    self.consecutive = 0
                if self.max_restarts is not None and self.consecutive >= self.max_restarts:
                    self.gave_up = True
                    _call(self._on_error, exc, self.restarts)
                    _call(self._on_give_up, exc)
                    return
                _call(self._on_error, exc, self.restarts)
                if self.stop_event.wait(delay):
                    return
                delay = min(delay * 2.0, self.max_backoff_s)
                self.restarts += 1
                self.consecutive += 1


def _call(fn: Callable | None, *args: object) -> None:
    """Run a reporting callback; a failing reporter must not take the worker down."""
    if fn is None:
        return
    try:
        fn(*args)
    except Exception:
        traceback.print_exc()
