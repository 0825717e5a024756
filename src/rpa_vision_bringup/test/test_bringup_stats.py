import math

from rpa_vision_bringup.stats import StreamStats


def test_rate_latency_and_missing_frames_against_hand_computation():
    s = StreamStats(expected_period_s=0.1)
    # stamps at 0.0, 0.1, 0.2, (0.3 and 0.4 lost), 0.5; each received 5 ms, 7 ms, ... later
    stamps = [0.0, 0.1, 0.2, 0.5]
    lat = [0.005, 0.007, 0.009, 0.011]
    for t, d in zip(stamps, lat, strict=True):
        s.add(t, t + d)
    assert s.count == 4
    assert s.missing == 2
    assert math.isclose(s.rate_hz, 3 / (0.511 - 0.005))
    assert math.isclose(s.latency_percentile_ms(50), 8.0)
    assert math.isclose(s.latency_percentile_ms(100), 11.0)
    summary = s.summary()
    assert summary["frames"] == 4 and summary["missing"] == 2


def test_out_of_order_and_empty_stream():
    s = StreamStats()
    assert s.rate_hz == 0.0 and math.isnan(s.latency_percentile_ms(50))
    s.add(1.0, 1.0)
    s.add(0.9, 1.1)
    assert s.out_of_order == 1


def test_steady_rate_excludes_the_warm_up():
    s = StreamStats(expected_period_s=0.1, warmup_s=1.0)
    s.add(0.0, 0.0)
    s.add(0.1, 0.6)           # a start-up stall of half a second
    for i in range(2, 31):    # then steady 10 Hz
        s.add(i * 0.1, 0.6 + (i - 1) * 0.1)
    assert math.isclose(s.steady_rate_hz, 10.0, rel_tol=1e-9)
    assert s.rate_hz < 9.0
    assert StreamStats().steady_rate_hz == 0.0


def test_diagnostics_missing_counts_per_publishing_node():
    """/diagnostics carries one array per node: two nodes at 1 Hz, interleaved, one losing 2 arrays -> 2
    missing (over one stream of both the 'period' would be 0.5 s and 'missing' a count of nothing)."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from rpa_vision_bringup.analysis import topic_stats

    def arr(name: str, t: float) -> DiagnosticArray:
        m = DiagnosticArray(status=[DiagnosticStatus(name=name, hardware_id="x")])
        m.header.stamp = Time(sec=int(t), nanosec=round((t % 1) * 1e9))
        return m

    msgs = []
    for i in range(20):
        msgs.append(("/diagnostics", round((1000 + i) * 1e9), arr("camera: camera", 1000.0 + i)))
        if i not in (7, 8):
            msgs.append(("/diagnostics", round((1000.3 + i) * 1e9), arr("vps_node: vps", 1000.3 + i)))
    # a burst of a third node's arrays 0.1 s apart: its own period, nothing missing
    msgs += [("/diagnostics", round((1005 + k / 10) * 1e9), arr("recorder: recorder", 1005 + k / 10)) for k in range(5)]
    d = topic_stats(sorted(msgs, key=lambda m: m[1]))["/diagnostics"]
    assert d["messages"] == 43 and d["publishers"] == 3
    assert d["missing"] == 2
