"""Declare ROS parameters with descriptors, and validate them with a clear message."""

from __future__ import annotations

import math
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from rpa_common.errors import UserError


def declare(node: Node, name: str, default: Any, description: str,
            min_value: float | None = None, max_value: float | None = None,
            choices: tuple[str, ...] | None = None, read_only: bool = False) -> Any:
    """Declare ``name`` with a descriptor and return its validated value.

    Numeric ranges are announced in the descriptor (so ``ros2 param describe`` shows
    them) and also checked here, because rclpy checks ranges only on later sets.
    Raises :class:`UserError` with the parameter name and the allowed values.
    """
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = "one of: " + ", ".join(choices)
    if min_value is not None or max_value is not None:
        lo = -math.inf if min_value is None else min_value
        hi = math.inf if max_value is None else max_value
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(
                from_value=int(max(lo, -(2**63))), to_value=int(min(hi, 2**63 - 1)), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(max(lo, -1e308)), to_value=float(min(hi, 1e308)), step=0.0)]
    try:
        value = node.declare_parameter(name, default, desc).value
    except Exception as exc:  # rclpy raises several types for a bad override
        raise UserError(f"parameter '{name}': {exc}") from None
    check(name, value, min_value, max_value, choices)
    return value


def check(name: str, value: Any, min_value: float | None = None, max_value: float | None = None,
          choices: tuple[str, ...] | None = None) -> None:
    """Validate one parameter value; raise :class:`UserError` naming the parameter."""
    if choices is not None and value not in choices:
        raise UserError(f"parameter '{name}' is {value!r}; expected one of {', '.join(choices)}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if isinstance(value, float) and not math.isfinite(value):
            raise UserError(f"parameter '{name}' must be finite, got {value}")
        if min_value is not None and value < min_value:
            raise UserError(f"parameter '{name}' is {value}; it must be >= {min_value}")
        if max_value is not None and value > max_value:
            raise UserError(f"parameter '{name}' is {value}; it must be <= {max_value}")
