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
