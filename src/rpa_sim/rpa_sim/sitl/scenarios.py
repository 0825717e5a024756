"""The flights flown against ArduCopter SITL, each judged on SITL's own truth (sim only).

Every scenario takes off in GUIDED on external navigation alone (no GNSS), flies its part and
lands in LAND, and returns a :class:`ScenarioResult`: figures (metres, seconds) and checks, each
with its measured value and threshold. The truth is ``SIM_STATE`` in the pad's frame
(:class:`rpa_sim.sitl.pilot.Pilot`); nothing here reads the estimates the vehicle flew on.

- ``smoke``: take off to 1.5 m, hover ``hold_s`` (default 10 s), land (the test suite's flight);
- ``hover``: take off to 1.5 m above the pad, hold ``hold_s`` (default 60 s): true horizontal
  position within 5 cm of the hold point at p95, 10 cm at most; the EKF's test ratios reported;
- ``land``: take off to 3 m, move 0.5 m off the pad, switch to LAND (precision landing on
  ``PLND_TYPE 1``): touchdown within 5 cm of the pad's centre (ArduPilot's autotest: 1.5 m);
- ``camera_loss``: hover, cover the camera for 3 s, uncover: what ArduPilot did (its texts, the
  EKF flags, the mode), how far the vehicle drifted, and how long until the EKF fused vision again;
- ``fast``: a square of ``square_m`` (1.2 m, the pad partly in view at its corners) flown twice at
  1.5 m, as a GCS flies a pattern: GUIDED position targets at the corners at 1 m/s
  (MAV_CMD_DO_CHANGE_SPEED): the tracking error against the commanded path (cross-track).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from rpa_sim.sitl.pilot import EKF_NAV_FLAGS, FlightError, Pilot

SCENARIOS = ("smoke", "hover", "land", "camera_loss", "fast")
HOVER_HEIGHT_M = 1.5
HOVER_P95_M, HOVER_MAX_M = 0.05, 0.10
SMOKE_P95_M, SMOKE_MAX_M = 0.10, 0.20
LAND_HEIGHT_M, LAND_OFFSET_M = 3.0, 0.5
TOUCHDOWN_GOAL_M = 0.05
ARDUPILOT_PRECLAND_ACCEPT_M = 1.5  # Tools/autotest: PrecisionLanding accepts a touchdown this close
SETTLE_S = 5.0
COVER_S = 3.0
RECOVER_TIMEOUT_S = 10.0
FAST_SPEED_MPS = 1.0
PRECLAND_WAIT_S = 10.0
CORNER_REACHED_M = 0.08
LEG_TIMEOUT_S = 15.0


@dataclass
class ScenarioResult:
    name: str
    figures: dict = field(default_factory=dict)
    checks: list[dict] = field(default_factory=list)

    def judge(self, check: str, passed: bool, detail: str) -> None:
        self.checks.append({"check": check, "passed": bool(passed), "detail": detail})

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(c["passed"] for c in self.checks)


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if len(a) else math.nan


def horizontal_errors(pilot: Pilot, t0: float, t1: float, point_ne: np.ndarray) -> np.ndarray:
    """True horizontal distances (m) from ``point_ne`` of the samples in [t0, t1]."""
    ps = np.array([s.p_ned[:2] for s in pilot.history.samples() if t0 <= s.t <= t1])
    return np.linalg.norm(ps - point_ne, axis=1) if len(ps) else np.zeros(0)


def ekf_figures(pilot: Pilot, t0: float, t1: float) -> dict:
    """EKF_STATUS_REPORT over [t0, t1]: the test ratios (innovation / its allowed size) median and p95,
    and the share of reports with every navigation flag."""
    rows = [m for t, m in pilot.log.ekf if t0 <= t <= t1]
    if not rows:
        return {"reports": 0}
    out: dict = {"reports": len(rows),
                 "nav_flags_share": float(np.mean([(m.flags & EKF_NAV_FLAGS) == EKF_NAV_FLAGS for m in rows]))}
    for f in ("velocity_variance", "pos_horiz_variance", "pos_vert_variance", "compass_variance"):
        a = np.array([getattr(m, f) for m in rows], dtype=float)
        out[f] = {"median": _pct(a, 50), "p95": _pct(a, 95), "max": float(a.max())}
    return out


def ekf_estimate_errors(pilot: Pilot, t0: float, t1: float) -> dict:
    """The EKF's own position (LOCAL_POSITION_NED) against the truth at the same instants."""
    errs, dz = [], []
    for t, p in pilot.log.local:
        if t0 <= t <= t1:
            truth = pilot.history.at(t)
            if truth is not None:
                errs.append(np.linalg.norm(p[:2] - truth[0][:2]))
                dz.append(truth[0][2] - p[2])  # > 0: the EKF puts the vehicle higher than it is
    a, z = np.array(errs), np.array(dz)
    return {"samples": len(a), "horizontal_median_m": _pct(a, 50), "horizontal_p95_m": _pct(a, 95),
            "height_error_median_m": _pct(z, 50)}


def take_off(pilot: Pilot, height_m: float) -> tuple[float, float]:
    """Wait for navigation, GUIDED, arm, climb; (when navigation was ready, when the climb ended)."""
    t_nav = pilot.wait_navigation()
    pilot.set_mode("GUIDED")
    pilot.arm()
    pilot.takeoff(height_m)
    return t_nav, time.time()


def hold(pilot: Pilot, point_ned: np.ndarray, seconds: float, step_s: float = 0.5) -> tuple[float, float]:
    """Hold ``point_ned`` (a GUIDED target re-sent every ``step_s``) for ``seconds``; (t0, t1)."""
    t0 = time.time()
    while time.time() - t0 < seconds:
        pilot.goto(point_ned)
        time.sleep(step_s)
        if not pilot.armed:
            raise FlightError(f"the vehicle disarmed while holding ({pilot.mode})")
    return t0, time.time()


def land_here(pilot: Pilot, timeout_s: float = 60.0) -> dict:
    """LAND, wait for the disarm; where it touched down (truth, pad frame) and when."""
    t_cmd = time.time()
    pilot.set_mode("LAND")
    t_dis = pilot.wait_disarmed(timeout_s)
    p = pilot.truth_ned()
    return {"land_commanded_s": t_cmd, "disarmed_s": t_dis, "touchdown_ne_m": [float(p[0]), float(p[1])],
            "touchdown_offset_m": float(np.hypot(p[0], p[1])), "descent_s": t_dis - t_cmd}


def _hover_core(pilot: Pilot, res: ScenarioResult, hold_s: float, p95_m: float, max_m: float) -> np.ndarray:
    t_nav, _ = take_off(pilot, HOVER_HEIGHT_M)
    res.figures["navigation_ready_s"] = t_nav
    point = np.array([0.0, 0.0, pilot.history.samples()[0].p_ned[2] - HOVER_HEIGHT_M])
    hold(pilot, point, SETTLE_S)
    t0, t1 = hold(pilot, point, hold_s)
    e = horizontal_errors(pilot, t0, t1, point[:2])
    res.figures.update({"hold_point_ned_m": point.tolist(), "hold_s": t1 - t0, "samples": len(e),
                        "horizontal_error_median_m": _pct(e, 50), "horizontal_error_p95_m": _pct(e, 95),
                        "horizontal_error_max_m": float(e.max()) if len(e) else math.nan,
                        "ekf": ekf_figures(pilot, t0, t1), "ekf_vs_truth": ekf_estimate_errors(pilot, t0, t1)})
    res.judge("hover", len(e) > 0 and _pct(e, 95) <= p95_m and float(e.max()) <= max_m,
              f"true horizontal error over {t1 - t0:.0f} s at {HOVER_HEIGHT_M:g} m: p95 {100 * _pct(e, 95):.1f} cm "
              f"<= {100 * p95_m:g} cm, max {100 * float(e.max()) if len(e) else math.nan:.1f} cm <= {100 * max_m:g} cm")
    return point


def _finish(pilot: Pilot, res: ScenarioResult) -> None:
    td = land_here(pilot)
    res.figures["landing"] = td
    res.judge("landed", True, f"touched down and disarmed {td['descent_s']:.1f} s after LAND, "
              f"{100 * td['touchdown_offset_m']:.1f} cm from the pad's centre")


def smoke(pilot: Pilot, res: ScenarioResult, hold_s: float = 10.0, **_: object) -> None:
    _hover_core(pilot, res, hold_s, SMOKE_P95_M, SMOKE_MAX_M)
    _finish(pilot, res)


def hover(pilot: Pilot, res: ScenarioResult, hold_s: float = 60.0, **_: object) -> None:
    _hover_core(pilot, res, hold_s, HOVER_P95_M, HOVER_MAX_M)
    _finish(pilot, res)


def land(pilot: Pilot, res: ScenarioResult, **_: object) -> None:
    take_off(pilot, LAND_HEIGHT_M)
    z0 = pilot.history.samples()[0].p_ned[2]
    off = LAND_OFFSET_M / math.sqrt(2.0)
    point = np.array([off, off, z0 - LAND_HEIGHT_M])
    hold(pilot, point, SETTLE_S)
    # as a pilot does: switch to LAND once precision landing has locked on ("PrecLand: Init Complete"
    # after 2 s of LANDING_TARGET without a 0.5 s gap), or after PRECLAND_WAIT_S without it
    locked = _precland_locked(pilot)
    deadline = time.time() + PRECLAND_WAIT_S
    while not locked and time.time() < deadline:
        hold(pilot, point, 0.5)
        locked = _precland_locked(pilot)
    res.figures["precland_locked_before_land"] = locked
    start = pilot.truth_ned()
    res.figures["start_offset_m"] = float(np.hypot(start[0], start[1]))
    res.figures["start_height_m"] = float(z0 - start[2])
    td = land_here(pilot)
    res.figures["landing"] = td
    res.judge("precision landing", bool(res.figures["precland_locked_before_land"]),
              "ArduCopter's precision landing locked on the LANDING_TARGETs before LAND ('PrecLand: Init Complete')"
              if res.figures["precland_locked_before_land"] else
              f"no 'PrecLand: Init Complete' in {SETTLE_S + PRECLAND_WAIT_S:g} s over the pad: LAND without it")
    res.judge("touchdown", td["touchdown_offset_m"] <= TOUCHDOWN_GOAL_M,
              f"{100 * td['touchdown_offset_m']:.1f} cm from the pad's centre (SITL truth) <= "
              f"{100 * TOUCHDOWN_GOAL_M:g} cm, from {100 * res.figures['start_offset_m']:.0f} cm off at "
              f"{res.figures['start_height_m']:.1f} m (ArduPilot's PrecisionLanding autotest accepts "
              f"{ARDUPILOT_PRECLAND_ACCEPT_M:g} m)")


def _precland_locked(pilot: Pilot) -> bool:
    """ArduCopter's precision landing is locked on: its last word was "Init Complete" (it locks once and
    stays locked, on the ground too, until "Target Lost" or "Init Failed")."""
    state = None
    for e in pilot.log.events:
        if e.kind == "text" and e.text.startswith("PrecLand: ") and e.text != "PrecLand: Target Found":
            state = e.text
    return state == "PrecLand: Init Complete"


def camera_loss(pilot: Pilot, res: ScenarioResult, cover: Callable[[bool], None] | None = None,
                health: Callable[[], str] | None = None, **_: object) -> None:
    if cover is None:
        raise FlightError("camera_loss needs a way to cover the camera")
    point = _hover_core(pilot, res, 10.0, HOVER_P95_M, HOVER_MAX_M)
    t_cover = time.time()
    cover(True)
    health_seen: list[tuple[float, str]] = []
    while time.time() - t_cover < COVER_S:
        pilot.goto(point)
        if health is not None:
            health_seen.append((time.time() - t_cover, health()))
        time.sleep(0.2)
    t_uncover = time.time()
    cover(False)
    try:
        t_back = pilot.wait(lambda: (pilot.ekf_flags & EKF_NAV_FLAGS) == EKF_NAV_FLAGS and pilot.armed,
                            RECOVER_TIMEOUT_S, "EKF3 to navigate again")
        recovered = t_back - t_uncover
    except FlightError:
        recovered = math.nan
    while time.time() - t_uncover < 5.0 and pilot.armed:
        pilot.goto(point)
        if health is not None:
            health_seen.append((time.time() - t_cover, health()))
        time.sleep(0.2)
    e = horizontal_errors(pilot, t_cover, time.time(), point[:2])
    flags = [(t - t_cover, m.flags) for t, m in pilot.log.ekf if t >= t_cover - 0.5]
    lost = [t for t, f in flags if (f & EKF_NAV_FLAGS) != EKF_NAV_FLAGS]
    events = [(round(ev.t - t_cover, 2), ev.text) for ev in pilot.log.events if ev.t >= t_cover - 0.5]
    res.figures.update({
        "cover_s": t_uncover - t_cover, "drift_max_m": float(e.max()) if len(e) else math.nan,
        "ekf_flags_lost_for_s": (max(lost) - min(lost)) if lost else 0.0, "ekf_recovered_after_uncover_s": recovered,
        "ekf_while_covered": ekf_figures(pilot, t_cover, t_uncover + 1.0),
        "events": events, "modes": [(round(t - t_cover, 2), m, a) for t, m, a in pilot.log.modes if t >= t_cover],
        "health": health_seen})
    reds = [s for _, s in health_seen if s == "ERROR"]
    res.judge("recovery", not math.isnan(recovered) and pilot.armed,
              f"EKF3 navigated on vision again {recovered:.1f} s after the camera was uncovered; the vehicle was "
              f"{'still flying' if pilot.armed else 'down'} in {pilot.mode}; drift "
              f"{100 * res.figures['drift_max_m']:.1f} cm")
    if health is not None:
        first_red = next((t for t, s in health_seen if s == "ERROR"), math.nan)
        went = f"went ERROR {first_red:.1f} s after covering" if reds else "never went ERROR"
        res.judge("health", bool(reds) and health_seen[-1][1] == "OK",
                  f"bridge health {went} and was {health_seen[-1][1] if health_seen else '?'} at the end")
    if pilot.armed:
        _finish(pilot, res)


def square_corners(side_m: float) -> np.ndarray:
    """The commanded square's corners, centred on the pad (north, east), the first one repeated at the end."""
    h = side_m / 2
    return np.array([[h, h], [h, -h], [-h, -h], [-h, h], [h, h]])


def _cross_track(p: np.ndarray, corners: np.ndarray) -> float:
    best = math.inf
    for a, b in itertools.pairwise(corners):
        ab = b - a
        s = min(max(float(np.dot(p - a, ab) / np.dot(ab, ab)), 0.0), 1.0)
        best = min(best, float(np.linalg.norm(p - (a + s * ab))))
    return best


def fast(pilot: Pilot, res: ScenarioResult, square_m: float = 1.2, laps: int = 2, **_: object) -> None:
    take_off(pilot, HOVER_HEIGHT_M)
    z = pilot.history.samples()[0].p_ned[2] - HOVER_HEIGHT_M
    corners = square_corners(square_m)
    # as a GCS flies a pattern: GUIDED position targets at the corners, at 1 m/s (MAV_CMD_DO_CHANGE_SPEED)
    pilot.command_long(mavlink2.MAV_CMD_DO_CHANGE_SPEED, 1, FAST_SPEED_MPS, -1)
    hold(pilot, np.array([*corners[0], z]), SETTLE_S)
    t0 = time.time()
    for _lap in range(laps):
        for c in corners[1:]:
            target = np.array([c[0], c[1], z])
            t_leg = time.time()
            while np.linalg.norm(pilot.truth_ned()[:2] - c) > CORNER_REACHED_M:
                if time.time() - t_leg > LEG_TIMEOUT_S:
                    raise FlightError(f"the corner {c.round(2).tolist()} was not reached in {LEG_TIMEOUT_S:g} s")
                pilot.goto(target)
                time.sleep(0.1)
    t1 = time.time()
    hold(pilot, np.array([0.0, 0.0, z]), 3.0)  # back over the pad's centre to land
    samples = [s for s in pilot.history.samples() if t0 <= s.t <= t1]
    c = np.array([_cross_track(s.p_ned[:2], corners) for s in samples])
    speed = np.array([np.hypot(s.v_ned[0], s.v_ned[1]) for s in samples])
    path_m = 4 * square_m * laps
    res.figures.update({"square_m": square_m, "speed_mps": FAST_SPEED_MPS, "laps": laps, "path_s": t1 - t0,
                        "mean_speed_mps": path_m / (t1 - t0), "max_speed_mps": float(speed.max()) if len(speed) else 0,
                        "cross_track_median_m": _pct(c, 50), "cross_track_p95_m": _pct(c, 95),
                        "cross_track_max_m": float(c.max()) if len(c) else math.nan,
                        "ekf": ekf_figures(pilot, t0, t1), "ekf_vs_truth": ekf_estimate_errors(pilot, t0, t1)})
    res.judge("tracked", len(c) > 0 and pilot.armed,
              f"flew {laps} laps of a {square_m:g} m square ({path_m:.1f} m) at up to {FAST_SPEED_MPS:g} m/s in "
              f"{t1 - t0:.1f} s (top speed {res.figures['max_speed_mps']:.2f} m/s): cross-track p95 "
              f"{100 * _pct(c, 95):.1f} cm, max {100 * res.figures['cross_track_max_m']:.1f} cm (reported)")
    _finish(pilot, res)


RUNNERS = {"smoke": smoke, "hover": hover, "land": land, "camera_loss": camera_loss, "fast": fast}


def run_scenario(name: str, pilot: Pilot, **kw: object) -> ScenarioResult:
    """Fly scenario ``name``; a FlightError becomes a failed check (the figures so far are kept)."""
    res = ScenarioResult(name)
    try:
        RUNNERS[name](pilot, res, **kw)
    except FlightError as exc:
        res.judge("flight", False, str(exc))
    res.figures["events"] = res.figures.get("events") or [(round(e.t, 3), e.text) for e in pilot.log.events]
    return res
