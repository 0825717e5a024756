import math

from rpa_vision_bringup.runner import ros_value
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


def test_ros_value_quotes_what_yaml_would_misread():
    assert ros_value(True) == "true"
    assert ros_value([1, 2.5]) == "[1,2.5]"
    assert ros_value("udpout:127.0.0.1:14550") == "udpout:127.0.0.1:14550"  # YAML reads it as a string
    assert ros_value("a: b") == "'a: b'"
    assert ros_value("") == "''"
    assert ros_value("sim") == "sim"
    assert ros_value("0") == "'0'"          # a V4L2 index given as a string parameter stays a string
    assert ros_value("true") == "'true'"
    assert ros_value("/dev/video0") == "/dev/video0"


def test_steady_rate_excludes_the_warm_up():
    s = StreamStats(expected_period_s=0.1, warmup_s=1.0)
    s.add(0.0, 0.0)
    s.add(0.1, 0.6)           # a start-up stall of half a second
    for i in range(2, 31):    # then steady 10 Hz
        s.add(i * 0.1, 0.6 + (i - 1) * 0.1)
    assert math.isclose(s.steady_rate_hz, 10.0, rel_tol=1e-9)
    assert s.rate_hz < 9.0
    assert StreamStats().steady_rate_hz == 0.0


def test_sim_autopilot_running_stats_equal_the_batch_summary():
    """The stand-in accumulates its summary per message (constant memory over a long soak); it must
    say exactly what the batch summary of every stored message says."""
    import math
    import random
    from types import SimpleNamespace

    from rpa_vision_bringup.sim_autopilot import VpeStats, summarize

    rng = random.Random(3)
    t, rc, msgs = 0.0, 0, []
    for i in range(500):
        t += 0.4 if i % 97 == 96 else rng.choice([0.033, 0.034, 0.05])
        rc = (rc + (1 if i % 150 == 149 else 0)) % 256
        cov = [math.nan] * 21 if i == 7 else ([0.0] * 21 if i == 9 else [0.01] * 21)
        msgs.append((t, SimpleNamespace(x=rng.random(), y=rng.random(), z=-rng.random(), yaw=rng.random(),
                                        reset_counter=rc, covariance=cov)))
    stats = VpeStats()
    for tm, m in msgs:
        stats.add(tm, m)
    assert stats.summary() == summarize(msgs)
    assert stats.summary()["gaps_over_300ms"] >= 5 and stats.summary()["resets"] == 3
    assert VpeStats().summary() == summarize([]) == {"vision_position_estimates": 0}
