"""One parameter style: a node's parameters as a declarative table (:class:`ParamSpec`).

The table is the one source of a node's parameters. From it:

- :meth:`ParamSpec.declare` declares each parameter with a ``ParameterDescriptor``
  (description, ``FloatingPointRange`` / ``IntegerRange``, choices in
  ``additional_constraints``, ``read_only``) and returns the validated values; an
  out-of-range, wrong-typed or renamed override is one :class:`UserError` line, which
  :func:`rpa_common.node_main.run_node` turns into exit code 2;
- :meth:`ParamSpec.help` is the node's ``--help`` text, so the help cannot drift;
- :meth:`ParamSpec.watch` validates ``ros2 param set`` of the *live* parameters with the
  same checks and then hands the new values to the node.

Every parameter is either read-only (the default: the node reads it once, and a later
set is refused by rclpy with "Trying to set a read-only parameter") or ``live=True``
(applied while running). :class:`Renamed` keeps an old name as a refused parameter that
names its successor.
"""

from __future__ import annotations

import difflib
import math
import textwrap
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult

from rpa_common.errors import UserError

_INT64 = (-(2**63), 2**63 - 1)


def _kind(value: Any) -> str:
    """The ROS parameter type of a Python value, in words."""
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (bytes, bytearray)):
        return "byte array"
    if isinstance(value, (list, tuple)):
        kinds = {_kind(v) for v in value}
        return f"{kinds.pop()} array" if len(kinds) == 1 else "array"  # [] or mixed
    return type(value).__name__


@dataclass(frozen=True)
class Param:
    """One parameter: its name, default (which fixes its type), description and limits.

    ``min`` / ``max`` bound a number (or every element of a number array); ``choices``
    lists a string's allowed values; ``length`` fixes an array's length; ``live``: the
    node applies a new value while running (otherwise the parameter is read-only).
    """

    name: str
    default: Any
    description: str
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None
    live: bool = False

    @property
    def kind(self) -> str:
        return _kind(self.default)

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(description=self.description, read_only=not self.live)
        constraints = []
        if self.choices:
            constraints.append("one of: " + ", ".join(self.choices))
        if self.length is not None:
            constraints.append(f"{self.length} values")
        if self.min is not None or self.max is not None:
            lo = -math.inf if self.min is None else self.min
            hi = math.inf if self.max is None else self.max
            if self.kind == "integer":
                desc.integer_range = [IntegerRange(from_value=int(max(lo, _INT64[0])),
                                                   to_value=int(min(hi, _INT64[1])), step=0)]
            elif self.kind == "float":
                desc.floating_point_range = [FloatingPointRange(from_value=float(max(lo, -1e308)),
                                                                to_value=float(min(hi, 1e308)), step=0.0)]
            else:
                constraints.append(f"each in [{lo:g}, {hi:g}]")
        desc.additional_constraints = "; ".join(constraints)
        return desc

    def check(self, value: Any) -> None:
        """Raise :class:`UserError` (one line, naming the parameter) unless ``value`` is allowed."""
        want, got = self.kind, _kind(value)
        if isinstance(value, tuple):
            value = list(value)
        if want != got and not (isinstance(value, list) and not value and want.endswith("array")):
            hint = ""
            if want == "float" and got == "integer":
                hint = f"; write {float(value)!r}"
            elif want == "float array" and got == "integer array":
                hint = f"; write {[float(v) for v in value]}"
            raise UserError(f"parameter '{self.name}' must be {_a(want)}, got {value!r}, {_a(got)}{hint}")
        if self.choices is not None and value not in self.choices:
            raise UserError(f"parameter '{self.name}' is {value!r}; expected one of {', '.join(self.choices)}")
        if self.length is not None and len(value) != self.length:
            raise UserError(f"parameter '{self.name}' must have {self.length} values, got {len(value)}: {value}")
        for v in value if isinstance(value, list) else (value,):
            _check_number(self.name, v, self.min, self.max)

    def help_line(self, width: int) -> str:
        facts = [f"default {_show(self.default)}"]
        if self.choices:
            facts.append("one of " + " | ".join(self.choices))
        if self.min is not None and self.max is not None:
            facts.append(f"{_show(self.min)} .. {_show(self.max)}")
        elif self.min is not None:
            facts.append(f">= {_show(self.min)}")
        elif self.max is not None:
            facts.append(f"<= {_show(self.max)}")
        if self.length is not None:
            facts.append(f"{self.length} values")
        if self.live:
            facts.append("live")
        head = f"  {self.name} ({self.kind}; {', '.join(facts)})"
        body = textwrap.fill(self.description, width, initial_indent=" " * 6, subsequent_indent=" " * 6)
        return f"{head}\n{body}"


@dataclass(frozen=True)
class Renamed:
    """A parameter's former name: setting it stops the node with a line naming ``new``."""

    old: str
    new: str

    @property
    def message(self) -> str:
        return f"parameter '{self.old}' was renamed to '{self.new}': use -p {self.new}:=..."


def _a(kind: str) -> str:
    return ("an " if kind[0] in "aeiou" else "a ") + kind


def _show(v: Any) -> str:
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return f"{v:.1f}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v).lower() if isinstance(v, bool) else str(v)


def _check_number(name: str, value: Any, min_value: float | None, max_value: float | None) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise UserError(f"parameter '{name}' must be finite, got {value}")
    if min_value is not None and value < min_value:
        raise UserError(f"parameter '{name}' is {value}; it must be >= {min_value}")
    if max_value is not None and value > max_value:
        raise UserError(f"parameter '{name}' is {value}; it must be <= {max_value}")


class ParamSpec:
    """A node's parameter table: ``ParamSpec(Param(...), ..., Renamed(...), notes="...")``."""

    def __init__(self, *entries: Param | Renamed, notes: str = "") -> None:
        self.params: dict[str, Param] = {}
        self.renamed: dict[str, Renamed] = {}
        for e in entries:
            name = e.name if isinstance(e, Param) else e.old
            if name in self.params or name in self.renamed:
                raise ValueError(f"parameter '{name}' is listed twice")
            if isinstance(e, Param):
                self.params[name] = e
            else:
                self.renamed[name] = e
        for r in self.renamed.values():
            if r.new not in self.params:
                raise ValueError(f"'{r.old}' is renamed to '{r.new}', which is not a parameter")
        self.notes = notes

    def __iter__(self) -> Iterator[Param]:
        return iter(self.params.values())

    def __getitem__(self, name: str) -> Param:
        return self.params[name]

    def __contains__(self, name: object) -> bool:
        return name in self.params

    @property
    def live(self) -> tuple[str, ...]:
        return tuple(p.name for p in self if p.live)

    def check(self, name: str, value: Any) -> None:
        """Validate one value against the table (raises :class:`UserError`)."""
        self.params[name].check(value)

    # ---- declaration ----------------------------------------------------------------------
    def declare(self, node: Any) -> dict[str, Any]:
        """Declare every parameter on ``node``; return ``{name: value}``, validated.

        A renamed parameter that was set is refused first, then an override that names no
        parameter of the table (a misspelling: ``signing_key_fle`` would leave signing off
        without a word), then each value is checked (type, range, choices, length); every
        problem is one :class:`UserError` line.
        """
        for r in self.renamed.values():
            if _override(node, r.old) is not None:
                raise UserError(r.message)
        self.refuse_unknown(node)
        return {p.name: self._declare_one(node, p) for p in self}

    def refuse_unknown(self, node: Any) -> None:
        """A :class:`UserError` naming the first override (``-p`` or a params file, for this node) that the
        table does not declare, with the closest declared name. ROS's own parameters are kept:
        whatever rclpy declared itself (``use_sim_time``, ``start_type_description_service``) and the
        ``qos_overrides.`` family."""
        for name in sorted(_override_names(node)):
            if name in self.params or name in self.renamed or name.startswith(ROS_PARAMETER_PREFIXES) \
                    or name in ROS_PARAMETERS or node.has_parameter(name):
                continue
            close = difflib.get_close_matches(name, list(self.params), n=1, cutoff=0.6)
            hint = f"; did you mean '{close[0]}'?" if close else \
                "; see --help for the parameters it takes"
            raise UserError(f"unknown parameter '{name}' for {node.get_name()}{hint}")

    def _declare_one(self, node: Any, p: Param) -> Any:
        try:
            value = node.declare_parameter(p.name, p.default, p.descriptor()).value
        except Exception as exc:  # rclpy refuses a wrong type or an out-of-range override itself
            raw = _override(node, p.name)
            if raw is not None:
                p.check(raw)  # our one-line message when it is ours to give
            raise UserError(f"parameter '{p.name}': {exc}") from None
        if isinstance(value, tuple):
            value = list(value)
        p.check(value)
        return value

    # ---- live parameters ------------------------------------------------------------------
    def watch(self, node: Any, apply: Callable[[dict[str, Any]], None],
              validate: Callable[[dict[str, Any]], str | None] | None = None) -> None:
        """Accept ``ros2 param set`` of the live parameters: check with the table, then ``apply``.

        ``validate(changes)`` may add a node-specific check (return a reason to refuse).
        ``apply(changes)`` runs after rclpy stored the values. Read-only parameters never
        get here: rclpy refuses them first.
        """

        def _on_set(parameters: list) -> SetParametersResult:
            changes = {}
            for prm in parameters:
                if prm.name in self.params:
                    value = list(prm.value) if isinstance(prm.value, (tuple, list)) else prm.value
                    try:
                        self.params[prm.name].check(value)
                    except UserError as exc:
                        return SetParametersResult(successful=False, reason=str(exc))
                    changes[prm.name] = value
            reason = validate(changes) if validate is not None and changes else None
            return SetParametersResult(successful=reason is None, reason=reason or "")

        def _after(parameters: list) -> None:
            changes = {prm.name: (list(prm.value) if isinstance(prm.value, (tuple, list)) else prm.value)
                       for prm in parameters if prm.name in self.params}
            if changes:
                apply(changes)

        node.add_on_set_parameters_callback(_on_set)
        node.add_post_set_parameters_callback(_after)

    # ---- --help -----------------------------------------------------------------------------
    def help(self, width: int = 96) -> str:
        """The parameter section of ``--help``, generated from the table."""
        lines = ["parameters (read-only unless marked live: those apply at once with `ros2 param set`):"]
        lines += [p.help_line(width) for p in self]
        if self.renamed:
            lines.append("renamed (refused, use the new name): "
                         + ", ".join(f"{r.old} -> {r.new}" for r in self.renamed.values()))
        if self.notes:
            lines += ["", self.notes]
        return "\n".join(lines)


ROS_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
ROS_PARAMETER_PREFIXES = ("qos_overrides.",)


def _override_names(node: Any) -> list[str]:
    """The names of the parameters given to ``node`` (command line and params files, already narrowed by
    rclpy to this node's name and the ``/**`` wildcard)."""
    overrides = getattr(node, "_parameter_overrides", None)  # rclpy has no public accessor for them
    return list(overrides) if isinstance(overrides, dict) else []


def _override(node: Any, name: str) -> Any:
    """The value given for ``name`` on the command line or in a params file, or None.

    Read by declaring ``name`` dynamically typed (public API), then undeclaring it.
    """
    if node.has_parameter(name):
        return None
    value = node.declare_parameter(name, None, ParameterDescriptor(dynamic_typing=True)).value
    node.undeclare_parameter(name)
    return list(value) if isinstance(value, (tuple, list)) else value
