"""The sweep: the effect rule on hand-made numbers, the config, and short real sweeps on generated data."""

from __future__ import annotations

import json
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


@pytest.mark.parametrize("diff, noise, effect", [
    (0.05, 0.02, "positive"),
    (-0.05, 0.02, "negative"),
    (0.019, 0.02, "within noise"),
    (-0.02, 0.02, "within noise"),      # exactly the spread: not distinguishable
    (0.001, 0.0, "positive"),           # no spread (one run): the sign decides
    (float("nan"), 0.01, "within noise"),
])
def test_classify_effect(diff, noise, effect):
    assert sweep.classify_effect(diff, noise) == effect


def test_compare_uses_the_larger_spread():
    base = sweep.Summary("baseline", [0.70, 0.72, 0.74])              # std 0.02
    noisy = sweep.Summary("v", [0.70, 0.76, 0.82])                    # mean 0.76, std 0.06
    c = sweep.compare(noisy, base)
    assert c["diff"] == pytest.approx(0.04) and c["noise"] == pytest.approx(0.06)
    assert c["effect"] == "within noise"                              # 4 pp < the variant's 6 pp spread
    clear = sweep.Summary("w", [0.80, 0.81, 0.82])
    assert sweep.compare(clear, base)["effect"] == "positive"
    one = sweep.compare(sweep.Summary("x", [0.5]), sweep.Summary("baseline", [0.6]))
    assert one["effect"] == "negative" and "single run" in one["note"]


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


FINALS = {  # (filters, pool_size) -> final accuracy per seed
    (32, 2): [0.70, 0.72],          # baseline, std 0.014
    (64, 2): [0.80, 0.82],          # clearly better
    (32, 3): [0.71, 0.73],          # +1 pp: within noise
    (32, 4): [0.50, 0.52],          # clearly worse
}


def _fake_trainer(mcfg, tcfg, split, out_dir=None, progress=True, log=None):
    final = FINALS[(mcfg.filters, mcfg.pool_size)][tcfg.seed]
    return _Result([_Epoch(1, final - 0.1), _Epoch(2, final)])


def test_sweep_table_from_known_finals(tmp_path):
    cfg = sweep.parse_config({"repeats": 2, "baseline": {"epochs": 2},
                              "variants": {"f64": {"filters": 64}, "p3": {"pool_size": 3}, "p4": {"pool_size": 4}}})
    res = sweep.run_sweep(cfg, _Split(), tmp_path, progress=False, trainer=_fake_trainer)
    eff = {r["variant"]: r["effect"] for r in res.rows}
    assert eff == {"baseline": "baseline", "f64": "positive", "p3": "within noise", "p4": "negative"}
    mean = {r["variant"]: r["mean"] for r in res.rows}
    assert mean["f64"] == pytest.approx(0.81)
    doc = json.loads((tmp_path / "effects.json").read_text())
    assert [r["effect"] for r in doc["table"]] == ["baseline", "positive", "within noise", "negative"]
    assert len(doc["runs"]) == 8 and doc["seeds"] == [0, 1]
    assert (tmp_path / "curves.png").read_bytes()[:8] == PNG_MAGIC
    md = (tmp_path / "effects.md").read_text()
    assert "| p4 | pool_size 2 -> 4 |" in md and "negative" in md
    assert (tmp_path / "effects.csv").read_text().splitlines()[0].startswith("variant,change,n,mean,spread")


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
    doc = json.loads((out / "effects.json").read_text())
    assert [r["variant"] for r in doc["table"]] == ["baseline", "filters_64", "pool_4x4"]
    assert len(doc["runs"]) == 6 and {r["seed"] for r in doc["runs"]} == {0, 1}
    # every row obeys the effect rule, recomputed from the per-run finals
    finals = {}
    for r in doc["runs"]:
        finals.setdefault(r["config"], []).append(r["final_val_acc"])
        assert len(r["history"]) == 1 and 0.0 <= r["final_val_acc"] <= 1.0
    for row in doc["table"][1:]:
        v, b = sweep.Summary("v", finals[row["variant"]]), sweep.Summary("b", finals["baseline"])
        assert row["effect"] == sweep.classify_effect(v.mean - b.mean, max(v.spread, b.spread))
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
