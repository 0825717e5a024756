"""Executables that moved to rpa_sim (issue 25) and keep their old name here:
``ros2 run rpa_mavlink_bridge sim_autopilot``
runs ``rpa_sim sim_autopilot`` (found through the ament index, as ``ros2 run`` finds it; this package imports
nothing of rpa_sim, which depends on it). Where rpa_sim is not installed (on the aircraft) it says so in one line."""

from __future__ import annotations

from rpa_common.ros2run import run_moved


def sim_autopilot() -> int:
    return run_moved("rpa_sim", "sim_autopilot", old="rpa_mavlink_bridge")
