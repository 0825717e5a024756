"""The sweep: the effect rule on hand-made numbers, the config, and short real sweeps on generated data."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import pytest

from rpa_cnn import sweep
from rpa_cnn.errors import CnnError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------- the effect rule, by hand

def test_spread_std_and_minmax_by_hand():
    assert sweep.spread([0.70, 0.72, 0.74], "std") == pytest.approx(0.02)
    assert sweep.spread([0.70, 0.72, 0.76], "minmax") == pytest.approx(0.03)
    assert sweep.spread([0.70], "std") == 0.0
    with pytest.raises(CnnError):
        sweep.spread([0.1, 0.2], "iqr")


@pytest.mark.parametrize("t", [0.5, 1.0, 2.0, 5.0, 12.706])
def test_t_distribution_matches_closed_forms(t):
    # df 1 is Cauchy: p = 1 - 2 atan|t| / pi; df 2: p = 1 - |t| / sqrt(2 + t^2)
    assert sweep.t_two_sided_p(t, 1) == pytest.approx(1 - 2 * math.atan(t) / math.pi, rel=1e-10)
    assert sweep.t_two_sided_p(t, 2) == pytest.approx(1 - t / math.sqrt(2 + t * t), rel=1e-10)
    assert sweep.t_two_sided_p(2.776445, 4) == pytest.approx(0.05, abs=1e-6)  # the t table's 97.5 % point, df 4


def test_paired_effect_by_hand():
    # d = 1, 2, 3 pp: mean 2, sd 1, se 1/sqrt(3), t = 2 sqrt(3) = 3.464 on 2 df, p = 1 - t / sqrt(2 + t^2)
    e = sweep.paired_effect([0.01, 0.02, 0.03])
    t = 2 * math.sqrt(3)
    assert e["t"] == pytest.approx(t) and e["p_value"] == pytest.approx(1 - t / math.sqrt(2 + t * t))
    assert e["effect"] == "within noise" and e["pairs"] == 3          # p 0.074: three pairs are not enough here
    lo, hi = e["ci95"]
    assert (lo + hi) / 2 == pytest.approx(0.02) and hi - lo == pytest.approx(2 * 4.302653 * 0.01 / math.sqrt(3))
    # consistent gains of 4-6 pp over 4 seeds: positive; losses: negative
    assert sweep.paired_effect([0.04, 0.05, 0.06, 0.05])["effect"] == "positive"
    assert sweep.paired_effect([-0.04, -0.05, -0.06, -0.05])["effect"] == "negative"
    # a big mean difference driven by one seed is not an effect (a mean-vs-spread rule can call it)
    assert sweep.paired_effect([0.30, -0.01, 0.02, 0.00])["effect"] == "within noise"
    # below 3 pairs no verdict, whatever the numbers
    two = sweep.paired_effect([0.15, 0.16])
    assert two["effect"] == "not enough repeats" and "3 needed" in two["note"] and two["diff"] == pytest.approx(0.155)
    assert sweep.paired_effect([0.0, 0.0, 0.0])["effect"] == "within noise"
    assert sweep.paired_effect([0.02, 0.02, 0.02])["effect"] == "positive"   # identical gains: p = 0


def test_mean_curve_over_runs_of_different_length():
    m, lo, hi = sweep.mean_curve([[0.5, 0.7, 0.9], [0.7, 0.9]], "minmax")
    assert m == pytest.approx([0.6, 0.8, 0.9])
    assert lo == pytest.approx([0.5, 0.7, 0.9]) and hi == pytest.approx([0.7, 0.9, 0.9])


def test_effective_sizes_capped_by_the_data():
    assert sweep.effective_sizes([50, 100, 250, 500, 1000], 300) == ([50, 100, 250, 300], [500, 1000])
    assert sweep.effective_sizes([5, 10], 300) == ([5, 10], [])
    assert sweep.effective_sizes([300], 300) == ([300], [])


# ---------------------------------------------------------------- the config

def test_default_config_is_tables_5_5_and_5_6():
    cfg = sweep.parse_config(None)
    assert cfg.baseline == {"filter_size": 3, "filters": 32, "input_size": 32, "pool_size": 2, "batch_size": 16,
                            "epochs": 10}
    assert {v.name: v.overrides for v in cfg.variants} == {
        "filter_4x4": {"filter_size": 4}, "filters_64": {"filters": 64}, "input_64": {"input_size": 64},
        "pool_4x4": {"pool_size": 4}, "batch_32": {"batch_size": 32}}
    assert cfg.repeats == 3 and cfg.spread == "std"


def test_shipped_yaml_is_the_builtin_default():
    shipped = Path(__file__).resolve().parents[1] / "config" / "sweep.yaml"
    assert sweep.load_config(shipped) == sweep.parse_config(None)


@pytest.mark.parametrize("raw, words", [
    ({"variants": {"a": {"filtr_size": 4}}}, "filtr_size"),
    ({"variants": {"a": {}}}, "changes nothing"),
    ({"repeats": 0}, "repeats"),
    ({"spread": "iqr"}, "spread"),
    ({"colour": 1}, "colour"),
    ({"data_size": {"sizes": [0, 10]}}, "sizes"),
])
def test_bad_config_is_a_clear_error(raw, words):
    with pytest.raises(CnnError, match=words):
        sweep.parse_config(raw)


# ---------------------------------------------------------------- the sweep machinery with a fake trainer

@dataclass
class _Epoch:
    epoch: int
    val_acc: float
    train_acc: float = 0.0
    train_loss: float = 0.0
    val_loss: float = 0.0
    gain: float | None = None
    seconds: float = 0.0


@dataclass
class _Result:
    history: list
    stopped_early: bool = False


class _Split:
    def __init__(self) -> None:
        self.classes, self.train, self.val = ["a", "b"], list(range(40)), list(range(10))
        self.skipped, self.root = [], ""


FINALS = {  # (filters, pool_size) -> final accuracy per seed 0, 1, 2
    (32, 2): [0.70, 0.72, 0.68],          # baseline
    (64, 2): [0.80, 0.83, 0.79],          # d = +10, +11, +11 pp: positive
    (32, 3): [0.73, 0.70, 0.69],          # d = +3, -2, +1 pp: within noise
    (32, 4): [0.50, 0.53, 0.47],          # d = -20, -19, -21 pp: negative
}


def _fake_trainer(mcfg, tcfg, split, out_dir=None, progress=True, log=None):
    final = FINALS[(mcfg.filters, mcfg.pool_size)][tcfg.seed]
    return _Result([_Epoch(1, final - 0.1), _Epoch(2, final)])


def test_sweep_table_from_known_finals(tmp_path):
    cfg = sweep.parse_config({"repeats": 3, "baseline": {"epochs": 2},
                              "variants": {"f64": {"filters": 64}, "p3": {"pool_size": 3}, "p4": {"pool_size": 4}}})
    res = sweep.run_sweep(cfg, _Split(), tmp_path, progress=False, trainer=_fake_trainer)
    eff = {r["variant"]: r["effect"] for r in res.rows}
    assert eff == {"baseline": "baseline", "f64": "positive", "p3": "within noise", "p4": "negative"}
    row = {r["variant"]: r for r in res.rows}
    assert row["f64"]["mean"] == pytest.approx(0.8067, abs=1e-4)
    assert row["f64"]["diff"] == pytest.approx(0.32 / 3) and row["f64"]["pairs"] == 3
    assert row["p3"]["ci95"][0] < 0 < row["p3"]["ci95"][1] and row["p4"]["ci95"][1] < 0
    doc = json.loads((tmp_path / "effects.json").read_text())
    assert [r["effect"] for r in doc["table"]] == ["baseline", "positive", "within noise", "negative"]
    assert len(doc["runs"]) == 12 and doc["seeds"] == [0, 1, 2] and "paired" in doc["effect_rule"]
    assert (tmp_path / "curves.png").read_bytes()[:8] == PNG_MAGIC
    md = (tmp_path / "effects.md").read_text()
    assert "| p4 | pool_size 2 -> 4 |" in md and "negative" in md and "p 0.0" in md
    assert (tmp_path / "effects.csv").read_text().splitlines()[0].startswith("variant,change,n,mean,spread")
    # two repeats (--quick): the differences, and no verdict
    cfg.repeats = 2
    res = sweep.run_sweep(cfg, _Split(), tmp_path / "two", progress=False, trainer=_fake_trainer)
    assert [r["effect"] for r in res.rows[1:]] == ["not enough repeats"] * 3
    assert res.rows[1]["diff"] == pytest.approx(0.105)
    assert "not enough repeats (2 paired repeat(s), 3 needed for the test)" in sweep.format_table(res.rows)


# ---------------------------------------------------------------- real sweeps on a generated set

@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory) -> Path:
    from rpa_cnn.synthetic import make_dataset

    root = tmp_path_factory.mktemp("sweepdata")
    make_dataset(root, classes=("circle", "stripes"), per_class=30, size=32, seed=3)
    return root


def test_sweep_cli_end_to_end_and_resume(tiny_data, tmp_path, capsys):
    out = tmp_path / "sweep"
    args = [str(tiny_data), "--out", str(out), "--epochs", "1", "--repeats", "2",
            "--variants", "filters_64,pool_4x4", "--no-progress"]
    assert sweep.main(args) == 0
    printed = capsys.readouterr().out
    assert "baseline" in printed and "filters_64" in printed and "pool_4x4" in printed
    assert printed.count("decoded the 60 images once") == 1 and "warmed torch up" in printed
    doc = json.loads((out / "effects.json").read_text())
    assert [r["variant"] for r in doc["table"]] == ["baseline", "filters_64", "pool_4x4"]
    assert len(doc["runs"]) == 6 and {r["seed"] for r in doc["runs"]} == {0, 1}
    # every row obeys the effect rule, recomputed from the per-run finals
    finals = {}
    for r in doc["runs"]:
        finals.setdefault(r["config"], []).append(r["final_val_acc"])
        assert len(r["history"]) == 1 and 0.0 <= r["final_val_acc"] <= 1.0
    for row in doc["table"][1:]:
        assert row["effect"] == "not enough repeats" and row["pairs"] == 2
        assert row["diff"] == pytest.approx((sum(finals[row["variant"]]) - sum(finals["baseline"])) / 2)
    assert doc["decode_seconds"] > 0 and doc["warmup_seconds"] > 0
    assert (out / "curves.png").read_bytes()[:8] == PNG_MAGIC
    assert (out / "runs" / "pool_4x4" / "seed1" / "history.csv").is_file()
    assert not (out / "runs" / "pool_4x4" / "seed1" / "checkpoint.pt").exists()   # only with --run-checkpoints
    # the same sweep again reuses every finished run
    assert sweep.main(args) == 0
    assert "6 runs (6 reused" in capsys.readouterr().out
    # another split of the same data (same counts, other files) is not reused
    assert sweep.main([*args, "--split-seed", "1", "--variants", "pool_4x4"]) == 0
    assert "4 runs (0 reused" in capsys.readouterr().out


def test_data_size_mode(tiny_data, tmp_path, capsys):
    out = tmp_path / "ds"
    assert sweep.main([str(tiny_data), "--out", str(out), "--data-size", "--sizes", "4,10,500", "--epochs", "1",
                       "--repeats", "2", "--no-progress"]) == 0
    doc = json.loads((out / "datasize.json").read_text())
    per_class = doc["available_per_class"]
    assert per_class == 24                                    # 30 per class, 6 to validation
    assert [r["per_class"] for r in doc["table"]] == [4, 10, 24] and doc["table"][-1]["all"]
    assert doc["dropped_sizes"] == [500]
    n_val = {json.loads(p.read_text())["n_val"] for p in out.glob("runs/*/*/run.json")}
    assert n_val == {12}                                      # one validation set for every size
    n_train = sorted({json.loads(p.read_text())["n_train"] for p in out.glob("runs/*/*/run.json")})
    assert n_train == [8, 20, 48]
    assert (out / "datasize.png").read_bytes()[:8] == PNG_MAGIC
    assert "exceed" in capsys.readouterr().err


def test_user_mistakes_exit_2_with_one_line(tiny_data, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("variants:\n  a: {filtr_size: 4}\n")
    assert sweep.main([str(tiny_data), "--out", str(tmp_path / "o"), "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sweep: error:") and "filtr_size" in err[0]
    assert sweep.main([str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert sweep.main([str(tiny_data), "--out", str(tmp_path / "o"), "--variants", "zzz", "--epochs", "1"]) == 2
    assert "zzz" in capsys.readouterr().err
    # a variant that cannot be built (4x4 pool at 32x32 with depth 3) fails before any training
    deep = tmp_path / "deep.yaml"
    deep.write_text("baseline: {depth: 3, epochs: 1}\nvariants:\n  p4: {pool_size: 4}\n")
    assert sweep.main([str(tiny_data), "--out", str(tmp_path / "o2"), "--config", str(deep)]) == 2
    assert "p4" in capsys.readouterr().err
    assert not (tmp_path / "o2" / "runs").exists()
