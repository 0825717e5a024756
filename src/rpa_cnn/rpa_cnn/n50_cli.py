"""``n50``: measure a trained CNN's own Johnson criteria (N50 per task) and write them as a criteria set.

    ./rpa run rpa_cnn n50 runs/x/model.onnx DATA --name mymodel [--critical-px PX | --sizes sizes.csv]
        [--task detection:bird+plane|background --task identification:sandpiper|plover | --tasks tasks.yaml]
        [--n-min 0.25 --n-max N --n-points 14] [--bootstrap 200] [--lapse fit|RATE] [--min-fit-p 0.01]
        [--seed 0] [--out DIR] [--install]

Writes to ``--out`` (default runs/n50_<name>): ``<name>.yaml`` (the criteria set ``cnn:<name>``
that rpa_sensor_quality loads), ``n50_report.json`` and ``n50.png``. ``--install`` also copies
the criteria file to the first criteria folder (``$RPA_CRITERIA_PATH``, else
``~/.local/share/rpa_vision/criteria``), where the node and the ``sensor_quality`` CLI find it
by name. Undecodable images are skipped and counted; a task whose fit the deviance rejects
(p < ``--min-fit-p``) is left out of the criteria set (if every task is, nothing is written and
it exits 2). User mistakes end in one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import cli_main, parse_cli_args

from rpa_cnn.errors import CnnError

PROG = "n50"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Measure P(correct) against cycles on target for a trained "
                                "CNN, fit the thesis Eq 4.8 N50 per task (forced-choice corrected, with a lapse term) "
                                "and write it as the criteria set cnn:<name> for rpa_sensor_quality.")
    p.add_argument("model", help="exported model (.onnx, .ts, or its run folder) with model.json beside it")
    p.add_argument("data", help="labelled set: one sub-folder per class (the model's class names)")
    p.add_argument("--name", required=True, help="criteria set name: served as cnn:<name>")
    p.add_argument("--out", "-o", default=None, help="output folder (default runs/n50_<name>)")
    g = p.add_argument_group("target size (one is required)")
    g.add_argument("--critical-px", type=float, default=None,
                   help="the target's critical dimension sqrt(H W) in pixels, the same for every image")
    g.add_argument("--sizes", default=None, help="CSV with path (relative to DATA) and critical_px, or w and h of the "
                   "bounding box (default DATA/sizes.csv when present)")
    g = p.add_argument_group("tasks (default: one 'recognition' task, every class an alternative)")
    g.add_argument("--task", action="append", default=[], metavar="NAME:A+B|C",
                   help="a forced-choice task: alternatives split by '|', classes of one alternative joined by '+' "
                        "(e.g. detection:bird+plane|background); repeat for more tasks")
    g.add_argument("--tasks", default=None, metavar="FILE", help="YAML/JSON: task -> list of alternatives")
    g = p.add_argument_group("the N grid and the fit")
    g.add_argument("--n-min", type=float, default=0.25, help="fewest cycles (default 0.25)")
    g.add_argument("--n-max", type=float, default=None,
                   help="most cycles (default: where every image is at the model's full input resolution)")
    g.add_argument("--n-points", type=int, default=14, help="log-spaced grid points (default 14)")
    g.add_argument("--bootstrap", type=int, default=200,
                   help="bootstrap resamples of the images (default 200; 0: none)")
    g.add_argument("--lapse", default="fit", metavar="fit|RATE",
                   help="the model's error rate at full resolution: fitted jointly with N50 (default 'fit'), or a "
                        "measured rate to hold fixed (e.g. 0.025)")
    g.add_argument("--min-fit-p", type=float, default=None, metavar="P",
                   help="a task whose deviance test gives p below this is not served (default 0.01; 0 serves "
                        "every fit)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--max-per-class", type=int, default=None, help="use at most this many images per class")
    p.add_argument("--backend", choices=("onnxruntime", "torch"), default="onnxruntime")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--install", action="store_true", help="also copy the criteria file into the criteria folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    return p


def run(a: argparse.Namespace) -> int:
    import yaml

    from rpa_cnn import n50
    from rpa_cnn.infer import Classifier, find_metadata
    from rpa_sensor_quality.criteria import criteria_dirs, criteria_from_dict

    lapse, min_p = _check_args(a)
    data = Path(a.data).expanduser()
    items = n50.load_set(data, a.critical_px, a.sizes, a.max_per_class)
    clf = Classifier.load(a.model, backend=a.backend, threads=a.threads)
    meta_path = find_metadata(clf.model_path)
    n50.check_model_set(clf.classes, items, str(meta_path))
    if a.task and a.tasks:
        raise CnnError("give --task or --tasks, not both")
    tasks = ([n50.parse_task(s, clf.classes) for s in a.task] if a.task else
             n50.load_tasks(a.tasks, clf.classes) if a.tasks else n50.default_tasks(clf.classes))
    if len({t.name for t in tasks}) != len(tasks):
        raise CnnError("task names are repeated")
    skipped: list = []
    items, caps = n50.input_caps(items, clf.input_size, clf.channels, skipped)
    grid = n50.n_grid(a.n_min, max(caps) if a.n_max is None else a.n_max, a.n_points)
    n50.check_grid_reaches(grid, items, caps, clf.input_size)
    fits = n50.measure(clf, items, tasks, grid, progress=not a.no_progress, seed=a.seed, skipped=skipped)
    for f in fits:
        n50.fit(f, a.bootstrap, a.seed, lapse=lapse)
    rejected = n50.judge(fits, min_p)
    prov = n50.default_provenance(clf.model_path, clf.metadata, data, items, grid, a.seed)
    prov.update(skipped_images=len(skipped), min_fit_p=min_p)
    doc = n50.criteria_document(a.name, fits, prov)
    out = Path(a.out or f"runs/n50_{a.name}")
    out.mkdir(parents=True, exist_ok=True)
    crit_file = out / f"{a.name}.yaml"
    report = n50.report_document(a.name, fits, prov, a.bootstrap, min_p)
    report["files"] = {"report": str(out / "n50_report.json"), "plot": str(out / "n50.png")}
    n50.plot_fits(fits, out / "n50.png", f"cnn:{a.name}: {Path(a.model).name} on {data.name} "
                  f"({len(items)} images)")
    if skipped:
        print(f"n50: {len(skipped)} undecodable image(s) skipped, e.g. {skipped[0].path}", file=sys.stderr)
    if len(rejected) == len(fits):
        (out / "n50_report.json").write_text(json.dumps(report, indent=1, allow_nan=False) + "\n")
        worst = rejected[0]
        raise CnnError(f"no criteria written: the deviance rejects every fit (e.g. {worst.task.name}: "
                       f"{worst.deviance:.1f} on {worst.df} df, p {worst.p_value:.3g} < {min_p:g}); see "
                       f"{out / 'n50_report.json'} and n50.png, or pass --min-fit-p 0 to serve it anyway")
    criteria_from_dict(doc, "the measured set")  # the file must load in rpa_sensor_quality
    text = ("# criteria set for rpa_sensor_quality, written by rpa_cnn n50\n"
            + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=110))
    crit_file.write_text(text)
    report["files"]["criteria"] = str(crit_file)
    if a.install:
        d = criteria_dirs()[0]
        d.mkdir(parents=True, exist_ok=True)
        (d / crit_file.name).write_text(text)
        report["files"]["installed"] = str(d / crit_file.name)
    (out / "n50_report.json").write_text(json.dumps(report, indent=1, allow_nan=False) + "\n")
    if a.json:
        print(json.dumps(report, indent=1, allow_nan=False))
        return 0
    _print_fits(fits, min_p)
    print(f"n50: criteria cnn:{a.name} in {crit_file}" + (f" (installed {report['files']['installed']})"
                                                         if a.install else "") + f"; report and plot in {out}")
    return 0


def _check_args(a: argparse.Namespace) -> tuple[float | None, float]:
    """The numeric options checked: (the fixed lapse or None to fit it, the least p a served fit needs)."""
    from rpa_cnn import n50
    from rpa_sensor_quality.criteria import check_model_name

    try:
        check_model_name(a.name)
    except Exception as exc:
        raise CnnError(f"--name: {exc}") from None
    if not 0 <= a.bootstrap <= n50.MAX_BOOTSTRAP:
        raise CnnError(f"--bootstrap must be in [0, {n50.MAX_BOOTSTRAP}], got {a.bootstrap}")
    min_p = n50.MIN_FIT_P if a.min_fit_p is None else a.min_fit_p
    if not 0.0 <= min_p < 1.0:
        raise CnnError(f"--min-fit-p must be in [0, 1), got {min_p}")
    if a.max_per_class is not None and a.max_per_class < 1:
        raise CnnError(f"--max-per-class must be >= 1, got {a.max_per_class}")
    return _lapse_arg(a.lapse), min_p


def _print_fits(fits, min_p: float) -> None:
    from rpa_cnn import n50

    for f in fits:
        h = n50.human_n50(f.task.name)
        print(f"n50: {f.task.name} ({f.task.describe()}, chance {f.task.chance:.3g}): N50 {f.n50:.3f} cycles "
              f"[{f.ci[0]:.3f}, {f.ci[1]:.3f}] (95 % bootstrap), lapse {f.lapse:.3f}"
              f"{'' if f.lapse_fitted else ' (given)'}, deviance {f.deviance:.2f} on {f.df} df, "
              f"p {f.p_value:.3g}" + ("" if f.bracketed else ", NOT bracketed by the grid")
              + (f", REJECTED (p < {min_p:g}): not served" if f.rejected else "")
              + ("" if h is None else f"; human {h:g}"))


def _lapse_arg(v: str) -> float | None:
    """``--lapse``: None to fit it, else the fixed rate."""
    if str(v).strip().lower() == "fit":
        return None
    try:
        x = float(v)
    except ValueError:
        raise CnnError(f"--lapse must be 'fit' or a rate in [0, 0.5), got {v!r}") from None
    if not 0.0 <= x < 0.5:
        raise CnnError(f"--lapse must be 'fit' or a rate in [0, 0.5), got {v!r}")
    return x


def main(argv: Sequence[str] | None = None) -> int:
    from rpa_common.memory import keep_large_buffers_unless_disabled

    keep_large_buffers_unless_disabled()  # degraded batches reuse heap pages (rpa_common.memory)
    return cli_main(lambda a: run(parse_cli_args(build_parser(), a)), argv, prog=PROG)


if __name__ == "__main__":
    sys.exit(main())
