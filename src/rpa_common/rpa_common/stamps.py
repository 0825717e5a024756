"""ROS time stamps <-> plain numbers: the one home for the conversion (pure Python, no rclpy).

Duck-typed: a ``stamp`` is anything with integer ``sec`` and ``nanosec`` fields
(builtin_interfaces/Time, rosgraph_msgs/Clock's ``clock``, a rosbags-decoded message), or
an rclpy ``Time`` (``nanoseconds``). Messages with a header use the ``header_*`` forms.

Seconds are ``sec + nanosec * 1e-9``, the formula every caller used before, so figures
computed from them do not move; nanoseconds are exact.
"""

from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of ``stamp`` (exact)."""
    ns = getattr(stamp, "nanoseconds", None)
    if ns is not None and not hasattr(stamp, "sec"):
        return int(ns)
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_s(stamp: Any) -> float:
    """Seconds of ``stamp`` as a float."""
    if not hasattr(stamp, "sec"):
        return stamp_ns(stamp) * 1e-9
    return stamp.sec + stamp.nanosec * 1e-9


def header_stamp_ns(msg: Any) -> int:
    """Nanoseconds of ``msg.header.stamp``."""
    return stamp_ns(msg.header.stamp)


def header_stamp_s(msg: Any) -> float:
    """Seconds of ``msg.header.stamp``."""
    return stamp_s(msg.header.stamp)


def sec_nanosec(ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of ``ns`` nanoseconds, as builtin_interfaces/Time holds them: ``nanosec`` in
    [0, 1e9), ``sec`` rounded down (so -1 ns is ``(-1, 999999999)``, as rclpy writes it)."""
    return divmod(int(ns), NS_PER_S)
