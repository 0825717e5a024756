"""``sensor_quality``: GSD, Johnson-criteria probabilities and the operational envelope from the shell.

Subcommands: ``gsd`` (one or more positions), ``envelope`` (grid, limits, ``--plot``),
``size`` (object size from a bounding box) and ``cameras`` (the database). Tables by
default, JSON with ``--json``. A bad input prints one line and exits 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence

import numpy as np
from rpa_common.cli import cli_main

from rpa_sensor_quality.camera_db import CameraDatabase, load_camera_info, load_database, resolve_camera
from rpa_sensor_quality.criteria import (
    CNN_PREFIX,
    CRITERIA,
    DEFAULT_CRITERIA,
    TARGETS,
    Criteria,
    Target,
    resolve_criteria,
)
from rpa_sensor_quality.envelope import Envelope, axis_spec, camera_dict, envelope, grid_axes, point
from rpa_sensor_quality.errors import SensorQualityError
from rpa_sensor_quality.optics import Camera, Footprint, target_size

PROG = "sensor_quality"
MAX_POSITIONS = 10_000  # altitudes one `gsd` call may list


# ---- argument groups ------------------------------------------------------------------
def _add_camera(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera (an id, a camera_info YAML, or explicit specs)")
    g.add_argument("--camera", default="", metavar="ID", help="camera id from the database (see `cameras`)")
    g.add_argument("--camera-info", default="", metavar="YAML", help="camera_calibration_parsers YAML")
    g.add_argument("--width-px", type=int, default=0, help="image width H_pix")
    g.add_argument("--height-px", type=int, default=0, help="image height V_pix")
    g.add_argument("--hfov-deg", type=float, default=0.0, help="horizontal field of view")
    g.add_argument("--sensor-width-mm", type=float, default=0.0, help="sensor width (with --focal-length-mm)")
    g.add_argument("--focal-length-mm", type=float, default=0.0, help="true focal length (not 35 mm equivalent)")
    g.add_argument("--db", default="", metavar="YAML", help="your camera database, extending the shipped one")


def _add_position(p: argparse.ArgumentParser, many: bool) -> None:
    g = p.add_argument_group("position")
    if many:
        g.add_argument("--altitude-m", type=float, nargs="+", required=True, help="height(s) above the target")
    else:
        g.add_argument("--altitude-m", type=float, required=True, help="height above the target")
    g.add_argument("--ground-range-m", type=float, default=0.0, help="horizontal distance to the target (default 0)")
    _add_look(g)


def _add_look(g: argparse._ArgumentGroup) -> None:
    g.add_argument("--look-angle-deg", type=float, default=None,
                   help="fixed gimbal look angle from nadir (default: the camera points at the target)")


def _add_target(p: argparse.ArgumentParser, required: bool) -> None:
    g = p.add_argument_group("target and tasks")
    g.add_argument("--target", default="", choices=["", *TARGETS], metavar="NAME",
                   help=f"a named target ({', '.join(TARGETS)})")
    g.add_argument("--target-m", type=float, nargs=2, metavar=("HEIGHT", "WIDTH"), help="target height and width")
    g.add_argument("--criteria", default=DEFAULT_CRITERIA, metavar="NAME",
                   help=f"{', '.join(CRITERIA)} (thesis N50 0.75/3/6, johnson 1/4/6.4, dori EN 62676-4 px/m), "
                        f"{CNN_PREFIX}<model> (measured by rpa_cnn's n50, found in $RPA_CRITERIA_PATH or "
                        "~/.local/share/rpa_vision/criteria) or a criteria file .yaml/.json")
    g.add_argument("--tasks", nargs="+", default=[], metavar="TASK", help="tasks (default: all of the criteria)")
    g.add_argument("--n50", type=float, nargs="+", default=[], metavar="VALUE",
                   help="custom threshold per task given with --tasks (cycles; px/m for dori)")
    p.set_defaults(target_required=required)


def _add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Image quality of a drone camera: GSD (thesis Eqs 4.1-4.6), Johnson-criteria "
                               "probabilities (Eqs 4.5-4.8) and the operational envelope.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{gsd,envelope,size,cameras}")

    p = sub.add_parser("gsd", help="GSD, footprint, cycles and probabilities at positions")
    _add_camera(p)
    _add_position(p, many=True)
    _add_target(p, required=False)
    _add_json(p)

    p = sub.add_parser("envelope", help="probability grids over altitude x ground range, limits, plot")
    _add_camera(p)
    _add_target(p, required=True)
    g = p.add_argument_group("grid")
    g.add_argument("--altitude-m", default="1:120:200", metavar="MIN:MAX:STEPS", help="default 1:120:200")
    g.add_argument("--ground-range-m", default="0:100:200", metavar="MIN:MAX:STEPS", help="default 0:100:200")
    _add_look(g)
    g.add_argument("--required-probability", type=float, default=0.5, help="default 0.5")
    p.add_argument("--plot", default="", metavar="OUT.png", help="write the contour map (thesis Figs 4.6/4.8/4.10)")
    p.add_argument("--compare", default="", metavar="NAME",
                   help="a second criteria set computed for the same camera, target and grid, its limits "
                        "printed and its envelope drawn beside (default: thesis when --criteria is a measured "
                        "cnn: set, else none; 'none' turns it off)")
    p.add_argument("--grid-rows", type=int, default=7, help="rows/columns of the coarse probability table (0: none)")
    _add_json(p)

    p = sub.add_parser("size", help="object size from its bounding box in pixels")
    _add_camera(p)
    _add_position(p, many=False)
    p.add_argument("--bbox-px", type=float, nargs=2, required=True, metavar=("WIDTH", "HEIGHT"),
                   help="bounding-box width (along image rows) and height in pixels")
    _add_json(p)

    p = sub.add_parser("cameras", help="list the camera database")
    p.add_argument("--db", default="", metavar="YAML", help="your camera database, extending the shipped one")
    _add_json(p)
    return parser


# ---- resolution of the arguments --------------------------------------------------------
def _camera(a: argparse.Namespace, db: CameraDatabase) -> Camera:
    if a.camera_info:
        if a.camera or a.width_px or a.height_px or a.hfov_deg or a.sensor_width_mm or a.focal_length_mm:
            raise SensorQualityError("--camera-info gives the whole camera; drop the other camera options")
        return load_camera_info(a.camera_info)
    return resolve_camera(db, a.camera, a.width_px, a.height_px, a.hfov_deg, a.sensor_width_mm, a.focal_length_mm)


def _target(a: argparse.Namespace) -> Target | None:
    if a.target and a.target_m:
        raise SensorQualityError("give --target or --target-m, not both")
    if a.target:
        return TARGETS[a.target]
    if a.target_m:
        return Target(*a.target_m)
    if a.target_required:
        raise SensorQualityError("the envelope needs a target: --target NAME or --target-m HEIGHT WIDTH")
    if a.tasks or a.n50:
        raise SensorQualityError("--tasks and --n50 need a target (--target or --target-m)")
    return None


def _criteria(a: argparse.Namespace) -> Criteria:
    return resolve_criteria(a.criteria, a.tasks, a.n50)


def _compare(a: argparse.Namespace, crit: Criteria) -> Criteria | None:
    """The set drawn beside the main one: --compare, else thesis (human observers) for a measured set."""
    name = a.compare
    if not name:
        name = DEFAULT_CRITERIA if (crit.provenance or crit.name.lower().startswith(CNN_PREFIX)) else "none"
    if name.lower() == "none":
        return None
    other = resolve_criteria(name)
    common = [t for t in crit.tasks if t in other.tasks]
    if not common:
        raise SensorQualityError(f"--compare {name}: the {other.name} criteria share no task with {crit.name} "
                                 f"({', '.join(crit.tasks)}); give --compare none or a set with those tasks")
    return other.select(common)


def parse_axis(name: str, spec: str, *, min_value: float, strict: bool) -> tuple[float, float, int]:
    """MIN:MAX:STEPS, validated (steps included) without building the axis."""
    parts = spec.split(":")
    if len(parts) != 3:
        raise SensorQualityError(f"{name} must be MIN:MAX:STEPS (e.g. 1:120:200), got {spec[:60]!r}")
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), float(parts[2])
    except ValueError:
        raise SensorQualityError(f"{name} must be MIN:MAX:STEPS of numbers, got {spec[:60]!r}") from None
    return axis_spec(name, lo, hi, n, min_value=min_value, strict=strict)


# ---- output ---------------------------------------------------------------------------
def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A plain-text table: numbers right-aligned, text left-aligned."""
    cells = [[str(h) for h in headers]] + [[_cell(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    numeric = [all(_is_num(r[i]) for r in rows) for i in range(len(headers))]
    lines = ["  ".join(c.rjust(w) if numeric[i] else c.ljust(w)
                       for i, (c, w) in enumerate(zip(r, widths, strict=True))).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _is_num(v: object) -> bool:
    if isinstance(v, (int, float)):
        return True
    try:
        float(str(v))
    except ValueError:
        return False
    return True


def _cell(v: object) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def _fp_text(fp: Footprint) -> str:
    if not fp.bounded:
        return (f"near edge {fp.near_m:.2f} m (width {fp.near_width_m:.2f} m), far edge beyond the horizon "
                f"(tilt {fp.tilt_deg:.1f} deg)")
    shape = "rectangle" if fp.tilt_deg == 0 else "trapezoid"
    return (f"{shape} {fp.near_width_m:.2f}-{fp.far_width_m:.2f} m wide x {fp.length_m:.2f} m long, "
            f"{fp.near_m:.2f} to {fp.far_m:.2f} m ahead, {fp.area_m2:.1f} m^2 (tilt {fp.tilt_deg:.1f} deg)")


def _print_json(obj: object) -> None:
    json.dump(obj, sys.stdout, indent=1, allow_nan=False)
    sys.stdout.write("\n")


def _target_line(t: Target) -> str:
    return (f"target     {t.name + ' ' if t.name else ''}{t.height_m * 1e3:.1f} x {t.width_m * 1e3:.1f} mm, "
            f"d_c {t.critical_dimension_m * 1e3:.2f} mm (Eq 4.5)")


# ---- subcommands ----------------------------------------------------------------------
def cmd_gsd(a: argparse.Namespace) -> int:
    cam = _camera(a, load_database(a.db))
    tgt = _target(a)
    crit = _criteria(a) if tgt is not None else None
    if len(a.altitude_m) > MAX_POSITIONS:
        raise SensorQualityError(f"{len(a.altitude_m)} altitudes given; at most {MAX_POSITIONS} per call")
    results = [point(cam, h, a.ground_range_m, a.look_angle_deg, tgt, crit) for h in a.altitude_m]
    if a.json:
        _print_json([r.to_dict() for r in results])
        return 0
    print(f"camera     {cam.describe()}")
    if tgt is not None:
        print(_target_line(tgt))
    headers = ["altitude m", "ground m", "slant m", "look deg", "GSD_H mm", "GSD_V mm", "GSD_avg mm", "px/m",
               "footprint W x L m"]
    if crit is not None:
        headers += ["cycles N"] + [f"P({t})" for t in crit.tasks]
    rows = []
    for r in results:
        geo, fp = r.gsd.geometry, r.footprint
        if not fp.bounded:
            fpt = "to the horizon"
        elif fp.tilt_deg == 0.0:
            fpt = f"{fp.near_width_m:.1f} x {fp.length_m:.1f}"
        else:
            fpt = f"{fp.near_width_m:.1f}-{fp.far_width_m:.1f} x {fp.length_m:.1f}"
        row = [float(geo.altitude_m), float(geo.ground_range_m), float(geo.slant_range_m),
               float(geo.look_angle_deg), float(r.gsd.h_m) * 1e3, float(r.gsd.v_m) * 1e3,
               float(r.gsd.avg_m) * 1e3, 1.0 / float(r.gsd.avg_m), fpt]
        if crit is not None:
            row += [r.cycles] + [f"{r.probability[t]:.3f}" for t in crit.tasks]
        rows.append(row)
    print(table(headers, rows))
    if len(results) == 1:
        print(f"footprint  {_fp_text(results[0].footprint)}")
    if crit is not None:
        print(f"criteria   {crit.name}: " + ", ".join(f"{t} {v:g} {crit.unit}" for t, v in crit.thresholds.items()))
    return 0


def _coarse(env: Envelope, i: int, n: int) -> str:
    ai = np.unique(np.linspace(0, env.altitude_m.size - 1, n).round().astype(int))[::-1]
    gi = np.unique(np.linspace(0, env.ground_range_m.size - 1, n).round().astype(int))
    headers = ["alt m \\ ground m"] + [f"{env.ground_range_m[j]:.4g}" for j in gi]
    rows = [[f"{env.altitude_m[k]:.4g}"] + [f"{env.probability[i, k, j]:.2f}" for j in gi] for k in ai]
    return table(headers, rows)


def cmd_envelope(a: argparse.Namespace) -> int:
    cam = _camera(a, load_database(a.db))
    tgt = _target(a)
    crit = _criteria(a)
    alt_spec = parse_axis("altitude", a.altitude_m, min_value=0.0, strict=True)
    gr_spec = parse_axis("ground range", a.ground_range_m, min_value=0.0, strict=False)
    if a.grid_rows < 0 or a.grid_rows > 1000:
        raise SensorQualityError(f"--grid-rows must be in [0, 1000], got {a.grid_rows}")
    alt, gr = grid_axes(alt_spec, gr_spec, len(crit.tasks))
    other = _compare(a, crit)
    env = envelope(cam, tgt, crit, alt, gr, a.required_probability, a.look_angle_deg)
    env2 = None if other is None else envelope(cam, tgt, other, alt, gr, a.required_probability, a.look_angle_deg)
    if a.plot:
        from rpa_sensor_quality.plot import plot_envelopes

        plot_envelopes([env] if env2 is None else [env, env2], a.plot)
    if a.json:
        d = env.to_dict()
        if crit.provenance:
            d["criteria_provenance"] = dict(crit.provenance)
        if env2 is not None:
            d["compare"] = env2.to_dict()
        d["plot"] = a.plot or None
        _print_json(d)
        return 0
    print(f"camera     {cam.describe()}")
    print(_target_line(tgt))
    look = "camera pointing at the target" if a.look_angle_deg is None else f"fixed look angle {a.look_angle_deg:g} deg"
    print(f"grid       altitude {alt[0]:g}-{alt[-1]:g} m x ground range {gr[0]:g}-{gr[-1]:g} m, "
          f"{alt.size} x {gr.size} points, {look}; computed in {env.compute_time_s * 1e3:.1f} ms")
    print(f"criteria   {crit.name}, required probability {env.required_probability:g}")
    prov = crit.provenance
    if prov:
        print(f"measured   model {prov.get('model', '?')}, data {prov.get('data', '?')}, {prov.get('date', '?')}")
    print()
    rows = []
    for e in (env,) if env2 is None else (env, env2):
        for lim in e.limits:
            fp = lim.footprint
            rows.append(([e.criteria.name] if env2 is not None else [])
                        + [lim.task, f"{lim.threshold:.4g} {e.criteria.unit}", lim.max_gsd_m * 1e3,
                           lim.max_altitude_m, lim.max_ground_range_m, f"{fp.near_width_m:.2f} x {fp.length_m:.2f}",
                           fp.area_m2])
    print(table((["criteria"] if env2 is not None else []) + [
        "task", "threshold", "max GSD_avg mm", "max altitude m (nadir)", "max ground range m",
        "footprint at max alt m", "area m^2"], rows))
    if a.grid_rows:
        for i, task in enumerate(env.tasks):
            print(f"\nP({task}):")
            print(_coarse(env, i, a.grid_rows))
    if a.plot:
        print(f"\nplot       {a.plot}")
    return 0


def cmd_size(a: argparse.Namespace) -> int:
    cam = _camera(a, load_database(a.db))
    s = target_size(cam, a.bbox_px[0], a.bbox_px[1], a.altitude_m, a.ground_range_m, a.look_angle_deg)
    if a.json:
        _print_json({"camera": cam.camera_id, "bbox_width_px": a.bbox_px[0], "bbox_height_px": a.bbox_px[1],
                     "altitude_m": a.altitude_m, "ground_range_m": a.ground_range_m,
                     "look_angle_deg": a.look_angle_deg, "gsd_h_m": s.gsd_h_m, "gsd_v_m": s.gsd_v_m,
                     "width_m": s.width_m, "height_m": s.height_m,
                     "critical_dimension_m": s.critical_dimension_m})
        return 0
    print(f"camera     {cam.describe()}")
    print(table(["bbox px", "GSD_H mm", "GSD_V mm", "width m", "height m", "d_c m"],
                [[f"{a.bbox_px[0]:g} x {a.bbox_px[1]:g}", s.gsd_h_m * 1e3, s.gsd_v_m * 1e3, s.width_m, s.height_m,
                  s.critical_dimension_m]]))
    return 0


def cmd_cameras(a: argparse.Namespace) -> int:
    db = load_database(a.db)
    cams = [db.cameras[k] for k in sorted(db.cameras)]
    if a.json:
        _print_json({"files": [str(f) for f in db.files], "cameras": [camera_dict(c) for c in cams]})
        return 0
    print(table(["id", "image px", "HFOV deg", "VFOV deg", "name"],
                [[c.camera_id, f"{c.width_px} x {c.height_px}", c.hfov_deg, c.vfov_deg, c.name] for c in cams]))
    print("\nfrom: " + ", ".join(str(f.resolve()) for f in db.files))
    return 0


COMMANDS = {"gsd": cmd_gsd, "envelope": cmd_envelope, "size": cmd_size, "cameras": cmd_cameras}


def _run(argv: Sequence[str] | None) -> int:
    a = build_parser().parse_args(argv)
    return COMMANDS[a.command](a)


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog=PROG)


if __name__ == "__main__":
    raise SystemExit(main())
