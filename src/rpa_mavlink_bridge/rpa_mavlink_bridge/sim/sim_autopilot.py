"""``sim_autopilot``: a stand-in ArduCopter for the simulated flight (no Pixhawk attached).

It is a real pymavlink endpoint (:class:`rpa_mavlink_bridge.sim.peer.AutopilotPeer`): it
sends ArduCopter HEARTBEATs in the chosen mode, confirms SET_GPS_GLOBAL_ORIGIN with
GPS_GLOBAL_ORIGIN, decodes every VISION_POSITION_ESTIMATE the bridge sends, and
echoes the newest one back as LOCAL_POSITION_NED at 5 Hz (as if its EKF fused it),
so the bridge's feedback topics carry data. On exit it prints what an EKF would
care about: message rate, gaps longer than ArduPilot's 300 ms health timeout,
resets, and whether any covariance claimed certainty (all zeros).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from rpa_common.cli import SignalStop, cli_main, parse_cli_args
from rpa_common.errors import UserError

EKF_TIMEOUT_S = 0.3  # ArduPilot: external navigation unhealthy after 300 ms without data


class VpeStats:
    """The same statistics as :func:`summarize`, accumulated one message at a time (constant memory:
    a stand-in left running for hours must not grow)."""

    def __init__(self) -> None:
        self.n = 0
        self.t_first = self.t_last = math.nan
        self.max_gap = 0.0
        self.gaps_over = 0
        self.resets = 0
        self.unknown = 0
        self.all_zero = 0
        self.last: object | None = None

    def add(self, t: float, m: object) -> None:
        if self.n:
            gap = t - self.t_last
            self.max_gap = max(self.max_gap, gap)
            self.gaps_over += gap > EKF_TIMEOUT_S
            self.resets += (m.reset_counter - self.last.reset_counter) % 256 != 0
        else:
            self.t_first = t
        self.n += 1
        self.t_last = t
        c = m.covariance
        self.unknown += math.isnan(c[0])
        self.all_zero += all(x == 0 for x in c)
        self.last = m

    def summary(self) -> dict:
        out: dict = {"vision_position_estimates": self.n}
        if not self.n:
            return out
        m = self.last
        span = self.t_last - self.t_first
        out.update({
            "rate_hz": round((self.n - 1) / span, 2) if self.n > 1 and span > 0 else 0.0,
            "max_gap_s": round(self.max_gap, 3),
            "gaps_over_300ms": int(self.gaps_over),
            "reset_counter_last": int(m.reset_counter),
            "resets": int(self.resets),
            "covariance_unknown": int(self.unknown),
            "covariance_all_zero": int(self.all_zero),
            "last_position_ned_m": [round(m.x, 3), round(m.y, 3), round(m.z, 3)],
            "last_yaw_deg": round(math.degrees(m.yaw), 2),
        })
        return out


def summarize(vpe: Sequence[tuple[float, object]]) -> dict:
    """Statistics of (arrival time, VISION_POSITION_ESTIMATE) pairs."""
    out: dict = {"vision_position_estimates": len(vpe)}
    if not vpe:
        return out
    t = [a for a, _ in vpe]
    gaps = [b - a for a, b in itertools.pairwise(t)]
    covs = [m.covariance for _, m in vpe]
    out.update({
        "rate_hz": round((len(t) - 1) / (t[-1] - t[0]), 2) if len(t) > 1 and t[-1] > t[0] else 0.0,
        "max_gap_s": round(max(gaps), 3) if gaps else 0.0,
        "gaps_over_300ms": sum(g > EKF_TIMEOUT_S for g in gaps),
        "reset_counter_last": int(vpe[-1][1].reset_counter),
        "resets": sum((b.reset_counter - a.reset_counter) % 256 != 0
                      for (_, a), (_, b) in itertools.pairwise(vpe)),
        "covariance_unknown": sum(math.isnan(c[0]) for c in covs),
        "covariance_all_zero": sum(all(x == 0 for x in c) for c in covs),
        "last_position_ned_m": [round(vpe[-1][1].x, 3), round(vpe[-1][1].y, 3), round(vpe[-1][1].z, 3)],
        "last_yaw_deg": round(math.degrees(vpe[-1][1].yaw), 2),
    })
    return out


def _parser() -> argparse.ArgumentParser:
    from rpa_mavlink_bridge.sim.peer import COPTER_MODES

    p = argparse.ArgumentParser(prog="sim_autopilot", description=__doc__.split("\n\n")[0])
    p.add_argument("--url", default="udpout:127.0.0.1:14550",
                   help="where the bridge listens (default udpout:127.0.0.1:14550, the bridge's default udpin)")
    p.add_argument("--mode", default="GUIDED_NOGPS", choices=sorted(COPTER_MODES), help="flight mode to report")
    p.add_argument("--armed", action="store_true", help="report the vehicle as armed")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to run (0 = until SIGINT)")
    p.add_argument("--summary", type=Path, default=None, help="write the summary JSON here")
    return p


def _run(argv: Sequence[str] | None) -> int:
    from rpa_mavlink_bridge.sim.peer import AutopilotPeer

    args = parse_cli_args(_parser(), argv)
    if args.duration < 0:
        raise UserError("--duration must be >= 0")
    stop = SignalStop()
    stats = VpeStats()
    counts = {"HEARTBEAT": 0, "SET_GPS_GLOBAL_ORIGIN": 0}

    def on_message(t: float, m: object) -> None:
        mtype = m.get_type()
        if mtype == "VISION_POSITION_ESTIMATE":
            stats.add(t, m)
        elif mtype in counts:
            counts[mtype] += 1

    try:
        peer = AutopilotPeer(args.url, heartbeat_rate_hz=1.0, mode=args.mode, armed=args.armed, confirm_origin=True,
                             keep=100, on_message=on_message)
    except OSError as exc:
        raise UserError(f"cannot open {args.url}: {exc.strerror or exc}") from None
    print(f"sim_autopilot: ArduCopter stand-in on {args.url}, mode {args.mode}", flush=True)
    with peer:
        _echo_until(peer, stats, lambda: stop.requested, args.duration)
    summary = stats.summary()
    summary["bridge_heartbeats"] = counts["HEARTBEAT"]
    summary["origin_set"] = bool(counts["SET_GPS_GLOBAL_ORIGIN"])
    print("sim_autopilot: " + json.dumps(summary), flush=True)
    if args.summary:
        args.summary.write_text(json.dumps(summary, indent=2))
    return 0


def _echo_until(peer: object, stats: VpeStats, stopped: Callable[[], bool], duration_s: float) -> None:
    """Echo the newest VISION_POSITION_ESTIMATE as LOCAL_POSITION_NED at 5 Hz until stopped or ``duration_s``."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    t0 = boot = next_echo = time.monotonic()
    while not stopped() and not (duration_s and time.monotonic() - t0 >= duration_s):
        time.sleep(0.02)
        if time.monotonic() >= next_echo:
            next_echo += 0.2
            m = stats.last
            if m is not None:
                peer.send(mavlink2.MAVLink_local_position_ned_message(
                    time_boot_ms=int((time.monotonic() - boot) * 1000) & 0xFFFFFFFF,
                    x=m.x, y=m.y, z=m.z, vx=0.0, vy=0.0, vz=0.0))


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="sim_autopilot")


if __name__ == "__main__":
    raise SystemExit(main())
