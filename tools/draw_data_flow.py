"""Draw the suite's data flow, the aircraft's parts apart from the world's (rpa_sim), as a PNG.

    python tools/draw_data_flow.py docs/data_flow.png

The boxes and arrows are the README's picture (section *Data flow*); each box names its package, and
the topic or link each arrow carries. Needs matplotlib (in the venv: ``./rpa exec python tools/...``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

WORLD, AIRCRAFT = "#fde9d9", "#dde9f7"

# name: (x, y, label, side)
BOXES = {
    "render": (1.6, 6.2, "rpa_sim.render\nrenderer, trajectories,\neffects, SimCamera", WORLD),
    "source": (1.6, 4.6, "rpa_sim.camera_source\nSimSource (source:=sim)\nregistered in the ament index", WORLD),
    "autopilot": (1.6, 1.6, "rpa_sim.autopilot\nsim_autopilot\n(ArduCopter stand-in)", WORLD),
    "flight": (1.6, 0.3, "rpa_sim.sim_flight (./rpa sim)\nstarts both sides, judges the flight", WORLD),
    "camera": (5.3, 4.6, "camera_node\n(rpa_camera)", AIRCRAFT),
    "vps": (8.9, 4.6, "vps_node\n(rpa_vps)", AIRCRAFT),
    "bridge": (8.9, 1.6, "bridge_node\n(rpa_mavlink_bridge)", AIRCRAFT),
    "bringup": (5.3, 0.3, "recorder, flight_monitor,\nanalyze_flight (rpa_vision_bringup)", AIRCRAFT),
}
# (from, to, label, style)
ARROWS = [
    ("render", "source", "frames + exact truth", "-|>"),
    ("source", "camera", "loaded by name\n(no import in rpa_camera)", "-|>"),
    ("camera", "vps", "camera/image_raw\ncamera_info", "-|>"),
    ("vps", "bridge", "vps/vehicle/pose_cov", "-|>"),
    ("bridge", "autopilot", "MAVLink 2: VISION_POSITION_ESTIMATE,\nLANDING_TARGET  /  ATTITUDE_QUATERNION", "<|-|>"),
    ("camera", "autopilot", "camera/ground_truth/target_pose\n(judged against, never flown on)", "-|>"),
]


W, H = 2.6, 0.95  # box size


def edge(frm: tuple[float, float], to: tuple[float, float], gap: float = 0.08) -> tuple[float, float]:
    """Where the line from box centre ``frm`` towards ``to`` leaves the box (plus ``gap``)."""
    dx, dy = to[0] - frm[0], to[1] - frm[1]
    sx = (W / 2 + gap) / abs(dx) if dx else float("inf")
    sy = (H / 2 + gap) / abs(dy) if dy else float("inf")
    k = min(sx, sy)
    return frm[0] + k * dx, frm[1] + k * dy


def draw(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch

    fig, ax = plt.subplots(figsize=(12, 6.6))
    ax.set_xlim(-0.4, 10.4)
    ax.set_ylim(-0.5, 7.4)
    ax.axis("off")
    ax.axvspan(-0.4, 3.5, color=WORLD, alpha=0.35, lw=0)
    ax.axvspan(3.5, 10.4, color=AIRCRAFT, alpha=0.35, lw=0)
    ax.axvline(3.5, color="0.3", lw=1.2, ls="--")
    ax.text(1.55, 7.1, "THE WORLD: rpa_sim (stands in for it)", ha="center", fontsize=12, weight="bold")
    ax.text(6.95, 7.1, "THE AIRCRAFT: what flies (imports nothing of rpa_sim)", ha="center", fontsize=12,
            weight="bold")
    for x, y, label, colour in BOXES.values():
        ax.add_patch(FancyBboxPatch((x - W / 2, y - H / 2), W, H, boxstyle="round,pad=0.05", fc=colour,
                                    ec="0.2", lw=1.2))
        ax.text(x, y, label, ha="center", va="center", fontsize=9)
    for a, b, label, style in ARROWS:
        ca, cb = BOXES[a][:2], BOXES[b][:2]
        (xa, ya), (xb, yb) = edge(ca, cb), edge(cb, ca)
        ax.annotate("", xy=(xb, yb), xytext=(xa, ya),
                    arrowprops={"arrowstyle": style, "lw": 1.4, "color": "0.15", "shrinkA": 0, "shrinkB": 0})
        ax.text((xa + xb) / 2, (ya + yb) / 2 + 0.08, label, ha="center", va="bottom", fontsize=7.5,
                color="0.1", bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1})
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path, help="the PNG to write")
    args = p.parse_args(argv)
    if args.out.suffix.lower() != ".png":
        print(f"draw_data_flow: error: {args.out} is not a .png", file=sys.stderr)
        return 2
    draw(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
