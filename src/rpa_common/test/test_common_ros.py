"""rpa_common's ROS helpers in a real rclpy graph."""

import pytest
from rpa_common.testing import ros_context, wait_for

pytestmark = pytest.mark.ros


def test_diagnostics_publish_counters_rates_and_values():
    from diagnostic_msgs.msg import DiagnosticArray
    from rpa_common.diagnostics import WARN, Diagnostics
    from rpa_common.qos import RELIABLE_QOS

    with ros_context("diag_pub") as node:
        got = []
        node.create_subscription(DiagnosticArray, "/diagnostics", got.append, RELIABLE_QOS)
        diag = Diagnostics(node, "unit", period_s=0.2, hardware_id="cam0")
        diag.count("frames", 10)
        diag.set("fps", 29.97)
        diag.error("decode errors", "bad step")
        diag.status(WARN, "degraded")
        assert wait_for(lambda: len(got) >= 1, 10)
        st = got[-1].status[0]
        kv = {k.key: k.value for k in st.values}
        assert st.name == "diag_pub: unit" and st.hardware_id == "cam0"
        assert st.level == WARN and st.message == "degraded"
        assert kv["frames"] == "10" and kv["decode errors"] == "1"
        assert kv["fps"] == "29.97" and kv["last error"] == "bad step"
        assert float(kv["frames rate (1/s)"]) > 0


def test_call_service_answers_and_names_a_silent_service():
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, GetParameters
    from rpa_common.testing import call_service

    with ros_context("call_service_probe") as node:
        node.declare_parameter("probe", 7)
        client = node.create_client(GetParameters, "/call_service_probe/get_parameters")
        assert client.wait_for_service(timeout_sec=10.0)
        res = call_service(client, GetParameters.Request(names=["probe"]), timeout_s=10.0)
        assert res.values[0].type == ParameterType.PARAMETER_INTEGER and res.values[0].integer_value == 7
        # a service nobody offers: the call never completes, and the error names it
        silent = node.create_client(DescribeParameters, "/nobody_here/describe_parameters")
        with pytest.raises(TimeoutError, match=r"no answer from /nobody_here/describe_parameters in 0\.3 s"):
            call_service(silent, DescribeParameters.Request(names=["x"]), timeout_s=0.3)


def test_diagnostics_watch_keeps_the_latest_status_of_its_prefix():
    from rpa_common.diagnostics import WARN, Diagnostics
    from rpa_common.testing import DiagnosticsWatch

    with ros_context("diag_watch") as node:
        watch = DiagnosticsWatch(node, "diag_watch: unit")
        other = DiagnosticsWatch(node, "someone_else")
        diag = Diagnostics(node, "unit", period_s=0.1)
        assert watch.counter("frames") == 0 and watch.level is None
        diag.count("frames", 4)
        diag.status(WARN, "slow")
        assert wait_for(lambda: watch.counter("frames") == 4 and watch.level == WARN, 10), watch.values
        assert watch.message == "slow" and other.values == {} and other.level is None
