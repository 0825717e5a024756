"""Timers on the steady clock: the one home for a node's housekeeping timers.

Under ``use_sim_time:=true`` a node's default timers run on ROS time, which stands still until
``/clock`` arrives and stops whenever it stops. Housekeeping — diagnostics, health, discovery,
writer checks, link polling — must keep running exactly then (the simulation died: health has
to turn red), so it runs on the steady clock. Data stamps still follow the node's clock.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def steady_clock() -> Any:
    from rclpy.clock import Clock, ClockType

    return Clock(clock_type=ClockType.STEADY_TIME)


def steady_timer(node: Any, period_s: float, callback: Callable[[], Any], **kw: Any) -> Any:
    """``node.create_timer`` on the steady clock (``kw``: ``callback_group``, ``autostart``)."""
    return node.create_timer(period_s, callback, clock=steady_clock(), **kw)
