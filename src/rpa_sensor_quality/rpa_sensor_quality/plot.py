"""Probability contour maps of an envelope (as the thesis's Figures 4.6, 4.8 and 4.10).

Ground range on x, altitude on y, filled probability contours per task, the required
probability drawn as a bold contour, the inverse-solve limit curve dashed over it, and the
largest altitude at nadir starred. :func:`plot_envelopes` draws several envelopes of the same
camera and target (e.g. a CNN's measured criteria and the human-observer thesis set) one row
each in its own column, a row per task, so the two can be read side by side.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rpa_sensor_quality.envelope import Envelope
from rpa_sensor_quality.errors import SensorQualityError


def plot_envelopes(envs: list[Envelope], path: str | Path, tasks: tuple[str, ...] = ()) -> Path:
    """Several envelopes side by side: a row per task (the first envelope's when ``tasks`` is empty),
    a column per envelope.

    A task another envelope lacks leaves its panel empty with a note.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise SensorQualityError(f"plot file must end in .png, got {path}")
    if not path.parent.is_dir():
        raise SensorQualityError(f"plot folder does not exist: {path.parent}")
    if not envs:
        raise SensorQualityError("nothing to plot: no envelope")
    env = envs[0]
    chosen = tasks or env.tasks
    for t in chosen:
        if t not in env.tasks:
            raise SensorQualityError(f"task '{t}' is not in the envelope (tasks: {', '.join(env.tasks)})")
    for e in envs:
        if e.altitude_m.size < 2 or e.ground_range_m.size < 2:
            raise SensorQualityError("a contour plot needs at least 2 altitudes and 2 ground ranges")
    n = len(chosen)
    # one envelope: a row of task panels; several: a row per task, the envelopes side by side
    rows, cols = (1, n) if len(envs) == 1 else (n, len(envs))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.6 * rows + 0.3), squeeze=False,
                             constrained_layout=True)
    for j, task in enumerate(chosen):
        for k, e in enumerate(envs):
            ax = axes[0, j] if len(envs) == 1 else axes[j, k]
            if task in e.tasks:
                _panel(fig, ax, e, task, label=len(envs) > 1)
            else:
                ax.text(0.5, 0.5, f"'{task}' is not in\nthe {e.criteria.name} criteria", ha="center",
                        va="center", transform=ax.transAxes)
                ax.set_axis_off()
    look = "camera on target" if env.look_angle_deg is None else f"fixed look angle {env.look_angle_deg:g} deg"
    names = " vs ".join(e.criteria.name for e in envs)
    fig.suptitle(f"{env.camera.camera_id or 'camera'} ({env.camera.width_px}x{env.camera.height_px} px, "
                 f"HFOV {env.camera.hfov_deg:.1f} deg), target d_c {env.target.critical_dimension_m * 1e3:.1f} mm,"
                 f"\n{names} criteria, {look}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _panel(fig, ax, env: Envelope, task: str, label: bool) -> None:
    gr, alt = env.ground_range_m, env.altitude_m
    levels = np.linspace(0.0, 1.0, 11)
    p_req = env.required_probability
    i = env.tasks.index(task)
    lim = env.limits[i]
    cf = ax.contourf(gr, alt, env.probability[i], levels=levels, cmap="viridis", vmin=0.0, vmax=1.0)
    ax.contour(gr, alt, env.probability[i], levels=levels[1:-1], colors="k", linewidths=0.4, alpha=0.5)
    ax.contour(gr, alt, env.probability[i], levels=[p_req], colors="red", linewidths=2.2)
    ax.plot([], [], color="red", lw=2.2, label=f"required P = {p_req:g}")
    ax.plot(gr, lim.limit_high_m, "w--", lw=1.0, label="inverse solve")
    ax.plot(gr, lim.limit_low_m, "w--", lw=1.0)
    if alt[0] <= lim.max_altitude_m <= alt[-1]:
        ax.plot([0.0], [lim.max_altitude_m], marker="*", ms=12, color="red", mec="w", clip_on=False,
                label=f"max altitude {lim.max_altitude_m:.1f} m")
    else:
        ax.plot([], [], " ", label=f"max altitude {lim.max_altitude_m:.1f} m (off the plot)")
    ax.set_xlim(gr[0], gr[-1])
    ax.set_ylim(alt[0], alt[-1])
    ax.set_xlabel("ground range to target (m)")
    ax.set_ylabel("altitude above target (m)")
    unit = "N50" if env.criteria.unit == "cycles" else "density"
    prefix = f"{env.criteria.name}: " if label else ""
    ax.set_title(f"{prefix}{task} ({unit} {lim.threshold:.3g} {env.criteria.unit})")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.6)
    fig.colorbar(cf, ax=ax, label=f"P({task})", ticks=levels[::2])
