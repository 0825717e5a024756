"""sim_autopilot, the ArduCopter stand-in of the simulated flight."""


def test_sim_autopilot_running_stats_equal_the_batch_summary():
    """The stand-in accumulates its summary per message (constant memory over a long soak); it must
    say exactly what the batch summary of every stored message says."""
    import math
    import random
    from types import SimpleNamespace

    from rpa_mavlink_bridge.sim.sim_autopilot import VpeStats, summarize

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
