"""rpa_common.params: the spec table declares, range-checks, refuses renamed names, generates
--help and applies live parameters; checked through rclpy's own parameter API and services."""

from contextlib import contextmanager

import pytest
from rpa_common.errors import UserError
from rpa_common.params import Param, ParamSpec, Renamed
from rpa_common.testing import ros_context, set_parameters, wait_for

SPEC = ParamSpec(
    Param("rate_hz", 30.0, "camera rate", 1.0, 120.0, live=True),
    Param("count", 5, "how many", 1, 10),
    Param("mode", "fast", "how", choices=("fast", "exact"), live=True),
    Param("xyz_m", [0.0, 0.0, 0.0], "a position", length=3),
    Param("board_inner_cols", 7, "inner corners per row", 2, 100),
    Renamed("board_cols", "board_inner_cols"),
    notes="Services: ~/thing.",
)


def test_check_accepts_the_bounds_and_the_choices():
    for name, value in (("rate_hz", 1.0), ("rate_hz", 120.0), ("count", 1), ("count", 10), ("mode", "exact"),
                        ("xyz_m", [1.0, -2.0, 3.5])):
        SPEC.check(name, value)


def test_check_gives_one_line_reasons():
    cases = [
        ("rate_hz", 500.0, "parameter 'rate_hz' is 500.0; it must be <= 120.0"),
        ("rate_hz", 0.5, "parameter 'rate_hz' is 0.5; it must be >= 1.0"),
        ("rate_hz", float("nan"), "parameter 'rate_hz' must be finite, got nan"),
        ("rate_hz", 30, "parameter 'rate_hz' must be a float, got 30, an integer; write 30.0"),
        ("count", "5", "parameter 'count' must be an integer, got '5', a string"),
        ("mode", "slow", "parameter 'mode' is 'slow'; expected one of fast, exact"),
        ("xyz_m", [1.0, 2.0], "parameter 'xyz_m' must have 3 values, got 2: [1.0, 2.0]"),
        ("xyz_m", [1, 2, 3], "parameter 'xyz_m' must be a float array, got [1, 2, 3], an integer array; "
                             "write [1.0, 2.0, 3.0]"),
    ]
    for name, value, message in cases:
        with pytest.raises(UserError) as err:
            SPEC.check(name, value)
        assert str(err.value) == message


def test_descriptors_carry_ranges_choices_and_read_only():
    d = SPEC["rate_hz"].descriptor()
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (1.0, 120.0)
    assert not d.read_only and d.description == "camera rate"
    d = SPEC["count"].descriptor()
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 10) and d.read_only
    assert SPEC["mode"].descriptor().additional_constraints == "one of: fast, exact"
    assert SPEC.live == ("rate_hz", "mode")


def test_help_lists_every_parameter_from_the_table():
    text = SPEC.help()
    for p in SPEC:
        assert f"  {p.name} (" in text and p.description in text
    assert "rate_hz (float; default 30.0, 1.0 .. 120.0, live)" in text
    assert "count (integer; default 5, 1 .. 10)" in text
    assert "mode (string; default 'fast', one of fast | exact, live)" in text
    assert "board_cols -> board_inner_cols" in text and text.endswith("Services: ~/thing.")


def test_a_table_with_a_twice_listed_or_dangling_name_is_refused():
    with pytest.raises(ValueError, match="listed twice"):
        ParamSpec(Param("a", 1, "x"), Param("a", 2, "y"))
    with pytest.raises(ValueError, match="not a parameter"):
        ParamSpec(Param("a", 1, "x"), Renamed("b", "c"))


@contextmanager
def _node(overrides: dict | None = None):
    """A node (not spinning) given ``-p`` overrides, in its own rclpy context."""
    import rclpy
    from rclpy.parameter import Parameter

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("p", context=ctx,
                             parameter_overrides=[Parameter(k, value=v) for k, v in (overrides or {}).items()])
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.mark.ros
@pytest.mark.parametrize(("overrides", "message"), [
    ({"rate_hz": 500.0}, "parameter 'rate_hz' is 500.0; it must be <= 120.0"),
    ({"count": 0}, "parameter 'count' is 0; it must be >= 1"),
    ({"rate_hz": 30}, "parameter 'rate_hz' must be a float, got 30, an integer; write 30.0"),
    ({"mode": "slow"}, "parameter 'mode' is 'slow'; expected one of fast, exact"),
    ({"xyz_m": [1.0]}, "parameter 'xyz_m' must have 3 values, got 1: [1.0]"),
    ({"board_cols": 9}, "parameter 'board_cols' was renamed to 'board_inner_cols': use -p board_inner_cols:=..."),
    ({"rate_hzz": 30.0}, "unknown parameter 'rate_hzz' for p; did you mean 'rate_hz'?"),
    ({"board_inner_col": 8}, "unknown parameter 'board_inner_col' for p; did you mean 'board_inner_cols'?"),
    ({"signing_key_file": "k"}, "unknown parameter 'signing_key_file' for p; see --help for the parameters it takes"),
])
def test_declare_refuses_a_bad_override_in_one_line(overrides, message):
    with _node(overrides) as node, pytest.raises(UserError) as err:
        SPEC.declare(node)
    assert str(err.value) == message


@pytest.mark.ros
def test_ros_own_parameters_are_not_unknown():
    with _node({"use_sim_time": True, "qos_overrides./camera/image_raw.publisher.depth": 3,
                "start_type_description_service": False, "count": 3}) as node:
        assert SPEC.declare(node)["count"] == 3


@pytest.mark.ros
def test_declare_returns_values_and_announces_descriptors():
    with _node({"count": 9, "xyz_m": [1.0, 2.0, 3.0]}) as node:
        values = SPEC.declare(node)
        assert values == {"rate_hz": 30.0, "count": 9, "mode": "fast", "xyz_m": [1.0, 2.0, 3.0],
                          "board_inner_cols": 7}
        desc = node.describe_parameter("count")
        assert desc.read_only and desc.integer_range[0].to_value == 10
        assert not node.has_parameter("board_cols")  # the renamed name is not left declared


@pytest.mark.ros
def test_set_parameters_service_refuses_read_only_applies_live_and_refuses_out_of_range():
    """A second node calls /<node>/set_parameters, as `ros2 param set` does."""
    with ros_context("spec_target") as node, ros_context("spec_client") as client:
        applied: list[dict] = []
        values = SPEC.declare(node)
        SPEC.watch(node, applied.append)
        (r,) = set_parameters(client, "/spec_target", {"count": 3})
        assert not r.successful and "read-only" in r.reason
        assert node.get_parameter("count").value == values["count"] == 5
        (r,) = set_parameters(client, "/spec_target", {"rate_hz": 60.0})
        assert r.successful, r.reason
        assert wait_for(lambda: applied == [{"rate_hz": 60.0}], 5), applied
        (r,) = set_parameters(client, "/spec_target", {"rate_hz": 500.0})
        assert not r.successful and "out of range" in r.reason
        (r,) = set_parameters(client, "/spec_target", {"mode": "slow"})
        assert not r.successful and r.reason == "parameter 'mode' is 'slow'; expected one of fast, exact"
        assert node.get_parameter("rate_hz").value == 60.0 and node.get_parameter("mode").value == "fast"
        assert applied == [{"rate_hz": 60.0}]


@pytest.mark.ros
def test_watch_validate_hook_can_refuse_a_combination():
    from rclpy.parameter import Parameter

    with _node() as node:
        SPEC.declare(node)
        applied: list[dict] = []
        SPEC.watch(node, applied.append,
                   validate=lambda ch: "exact needs rate_hz <= 50" if ch.get("mode") == "exact" else None)
        (r,) = node.set_parameters([Parameter("mode", value="exact")])
        assert not r.successful and r.reason == "exact needs rate_hz <= 50"
        assert node.get_parameter("mode").value == "fast" and applied == []
