"""The thesis's one-at-a-time parameter study (Tables 5.5-5.7, Fig. 5.9) and a data-size study.

``sweep DATA_DIR --out DIR [--config sweep.yaml]`` trains the baseline (Table 5.5) and every
variant (Table 5.6: ONE knob changed each) ``repeats`` times with seeds ``seed, seed+1, ...``
(the same seeds for every variant, on the same fixed split), then writes

* ``curves.png``: mean validation accuracy per epoch with a band (min-max or +-std) per variant
  against the baseline, like Fig. 5.9;
* ``effects.json`` / ``effects.csv`` / ``effects.md`` and the printed table: each variant's final
  validation accuracy (mean +- spread, min, max) and its effect against the baseline (Table 5.7);
* ``runs/<variant>/seed<k>/``: each training run's history.csv/json and ``run.json`` (with
  ``--run-checkpoints`` also train's per-epoch checkpoint.pt and history.png); a run whose
  ``run.json`` matches its knobs and the exact split is reused, so an interrupted sweep resumes.

The effect rule (:func:`paired_effect`): every variant runs with the same seeds as the baseline
on the same split, so each seed gives a paired difference ``d = final(variant) -
final(baseline)``. A two-sided paired t-test on the d's decides: "positive" or "negative" when
p < 0.05, else "within noise"; with fewer than 3 pairs there is no test and the effect is "not
enough repeats" (``--quick``'s 2 repeats show the differences, not a verdict). The table gives
the mean d, its 95 % t-interval and p. The spread column (``spread: std``, the default, or half
the min-max range with ``spread: minmax``) describes each configuration's repeats. Images are
decoded and torch is warmed up once before the first run (reported once), so s/run is training
only.

``sweep DATA_DIR --data-size --sizes 50,100,250,500,1000`` trains the baseline on at most N
training images per class (the validation set stays the same for every N), ``repeats`` times
each, and writes ``datasize.{json,csv,md,png}``: the thesis's open question (7.2), how many
images per class are needed. Sizes above what the data set has are replaced by "all".

The code is split along its concerns: :mod:`.config` (Tables 5.5/5.6, the YAML), :mod:`.run` (the
runs and their reuse), :mod:`.stats` (the spread and the paired effect test), :mod:`.report` (tables and
files), :mod:`.plots` and :mod:`.cli` (the ``sweep`` console script).
"""

from rpa_cnn.sweep.cli import build_parser, main
from rpa_cnn.sweep.config import (
    DEFAULT_CONFIG,
    RESERVED,
    SweepConfig,
    Variant,
    change_text,
    load_config,
    parse_config,
    parse_sizes,
    split_knobs,
)
from rpa_cnn.sweep.plots import plot_curves, plot_data_size
from rpa_cnn.sweep.report import format_data_size, format_table, write_data_size, write_sweep
from rpa_cnn.sweep.run import (
    RunRecord,
    SweepResult,
    Trainer,
    effective_sizes,
    run_data_size,
    run_sweep,
    split_id,
    warm_decode,
)
from rpa_cnn.sweep.stats import (
    EFFECTS,
    MIN_REPEATS,
    Summary,
    effects_table,
    mean_curve,
    paired_diffs,
    paired_effect,
    spread,
    t_two_sided_p,
)

__all__ = [
    "DEFAULT_CONFIG",
    "EFFECTS",
    "MIN_REPEATS",
    "RESERVED",
    "RunRecord",
    "Summary",
    "SweepConfig",
    "SweepResult",
    "Trainer",
    "Variant",
    "build_parser",
    "change_text",
    "effective_sizes",
    "effects_table",
    "format_data_size",
    "format_table",
    "load_config",
    "main",
    "mean_curve",
    "paired_diffs",
    "paired_effect",
    "parse_config",
    "parse_sizes",
    "plot_curves",
    "plot_data_size",
    "run_data_size",
    "run_sweep",
    "split_id",
    "split_knobs",
    "spread",
    "t_two_sided_p",
    "warm_decode",
    "write_data_size",
    "write_sweep",
]
