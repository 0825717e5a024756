"""Logging that never raises, throttled per kind of message: the one home for it.

rclpy's logger keeps a context per *call site* and raises ``ValueError: Logger severity
cannot be changed between calls`` when one site logs at two severities (or with other
filter arguments). A helper that forwards ``level`` through one line of code trips it
the first time a second severity comes along, and in a worker thread that kills the
thread. :class:`SafeLog` avoids that by construction:

- each severity has its own call site into rclpy, and rclpy's own filters
  (``throttle_duration_sec``, ``once``) are never used, so no context can conflict;
- throttling is done here, per *key* (by default the message with its numbers blanked,
  so ``"dropped 3 frames"`` and ``"dropped 4 frames"`` are one kind), thread-safe;
- any exception from the logging backend (a shut-down context, a closed stream) is
  swallowed, and the line goes to stderr instead: logging never raises.

It takes anything with ``debug/info/warning/error`` methods (an rclpy logger, or a
node's ``get_logger()``), so the core libraries can use it with a stdlib logger too.
"""

from __future__ import annotations

import re
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

_NUMBER = re.compile(r"[-+]?\d+(\.\d+)?([eE][-+]?\d+)?")

LEVELS = ("debug", "info", "warning", "error", "fatal")


class _Logger(Protocol):
    def debug(self, message: str) -> Any: ...
    def info(self, message: str) -> Any: ...
    def warning(self, message: str) -> Any: ...
    def error(self, message: str) -> Any: ...


def message_kind(message: str) -> str:
    """The throttle key of a message: its text with every number blanked."""
    return _NUMBER.sub("#", message)


class Throttle:
    """At most one pass per key per ``period_s`` (monotonic clock), thread-safe.

    ``suppressed(key)`` tells how many calls were refused since the last pass, so a
    line that gets through can say how many like it were held back.
    """

    def __init__(self, period_s: float = 2.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.period_s = float(period_s)
        self._clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}
        self._lock = threading.Lock()

    def allow(self, key: str, period_s: float | None = None) -> bool:
        period = self.period_s if period_s is None else float(period_s)
        now = self._clock()
        with self._lock:
            if now - self._last.get(key, -float("inf")) < period:
                self._held[key] = self._held.get(key, 0) + 1
                return False
            self._last[key] = now
            return True

    def take_suppressed(self, key: str) -> int:
        with self._lock:
            return self._held.pop(key, 0)


class SafeLog:
    """A node's logger that never raises and throttles per kind of message.

    ``log.warning("pose dropped: stale")`` logs at most once per ``period_s`` for that
    kind; ``key=`` names the kind explicitly (e.g. a drop reason); ``throttle=False``
    always logs (start-up lines, state changes).
    """

    def __init__(self, logger: _Logger | Callable[[], _Logger], period_s: float = 2.0,
                 stream: Any = None) -> None:
        self._get = logger if callable(logger) and not hasattr(logger, "info") else (lambda: logger)
        self.throttle = Throttle(period_s)
        self._stream = stream
        self.failures = 0  # times the backend raised (then the line went to stderr)

    # One call site per severity into the backend: rclpy's per-site contexts never conflict.
    def _emit(self, level: str, message: str) -> None:
        try:
            logger = self._get()
            if level == "debug":
                logger.debug(message)
            elif level == "info":
                logger.info(message)
            elif level == "warning":
                logger.warning(message)
            elif level == "error":
                logger.error(message)
            else:
                getattr(logger, "fatal", logger.error)(message)
        except Exception as exc:  # logging must never take a thread down
            self.failures += 1
            try:
                stream = self._stream or sys.stderr
                stream.write(f"[{level.upper()}] {message} (logger failed: {type(exc).__name__}: {exc})\n")
                stream.flush()
            except Exception:  # nothing left to report to
                pass

    def log(self, level: str, message: str, key: str | None = None, throttle: bool = True,
            period_s: float | None = None) -> bool:
        """Log ``message`` at ``level``; return whether it was emitted (False: throttled)."""
        level = level if level in LEVELS else "info"
        try:
            if throttle:
                k = f"{level}:{key if key is not None else message_kind(message)}"
                if not self.throttle.allow(k, period_s):
                    return False
                held = self.throttle.take_suppressed(k)
                if held:
                    message = f"{message} (+{held} like it suppressed)"
        except Exception:  # a broken throttle must not silence or raise
            pass
        self._emit(level, message)
        return True

    def debug(self, message: str, **kw: Any) -> bool:
        return self.log("debug", message, **kw)

    def info(self, message: str, **kw: Any) -> bool:
        return self.log("info", message, **kw)

    def warning(self, message: str, **kw: Any) -> bool:
        return self.log("warning", message, **kw)

    def error(self, message: str, **kw: Any) -> bool:
        return self.log("error", message, **kw)
