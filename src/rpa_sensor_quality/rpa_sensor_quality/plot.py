"""Probability contour maps of an envelope (as the thesis's Figures 4.6, 4.8 and 4.10).

Ground range on x, altitude on y, filled probability contours per task, the required
probability drawn as a bold contour, the inverse-solve limit curve dashed over it, and the
largest altitude at nadir starred.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rpa_sensor_quality.envelope import Envelope
from rpa_sensor_quality.errors import SensorQualityError


def plot_envelope(env: Envelope, path: str | Path, tasks: tuple[str, ...] = ()) -> Path:
    """Write a PNG with one panel per task (all tasks of the envelope when ``tasks`` is empty)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise SensorQualityError(f"plot file must end in .png, got {path}")
    if not path.parent.is_dir():
        raise SensorQualityError(f"plot folder does not exist: {path.parent}")
    chosen = tasks or env.tasks
    for t in chosen:
        if t not in env.tasks:
            raise SensorQualityError(f"task '{t}' is not in the envelope (tasks: {', '.join(env.tasks)})")
    if env.altitude_m.size < 2 or env.ground_range_m.size < 2:
        raise SensorQualityError("a contour plot needs at least 2 altitudes and 2 ground ranges")
    n = len(chosen)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 4.6), squeeze=False, constrained_layout=True)
    gr, alt = env.ground_range_m, env.altitude_m
    levels = np.linspace(0.0, 1.0, 11)
    p_req = env.required_probability
    for ax, task in zip(axes[0], chosen, strict=True):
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
        ax.set_title(f"{task} ({unit} {lim.threshold:g} {env.criteria.unit})")
        ax.legend(loc="upper right", fontsize=7, framealpha=0.6)
        fig.colorbar(cf, ax=ax, label=f"P({task})", ticks=levels[::2])
    look = "camera on target" if env.look_angle_deg is None else f"fixed look angle {env.look_angle_deg:g} deg"
    fig.suptitle(f"{env.camera.camera_id or 'camera'} ({env.camera.width_px}x{env.camera.height_px} px, "
                 f"HFOV {env.camera.hfov_deg:.1f} deg), target d_c {env.target.critical_dimension_m * 1e3:.1f} mm, "
                 f"{env.criteria.name} criteria, {look}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
