"""Training: learns the generated set, history files, determinism, early stopping, resume, the CLI."""

from __future__ import annotations

import csv
import json

import pytest

from rpa_cnn.cli import main
from rpa_cnn.data import find_dataset
from rpa_cnn.errors import CnnError
from rpa_cnn.model import ModelConfig
from rpa_cnn.synthetic import make_dataset
from rpa_cnn.train import TrainConfig, train


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("ds"), classes=("circle", "stripes"), per_class=80, seed=1)


def test_short_run_on_the_generated_set_is_well_above_chance(ds, tmp_path):
    split = find_dataset(ds)
    res = train(ModelConfig(), TrainConfig(epochs=3), split, out_dir=tmp_path, progress=False, log=None)
    assert len(res.history) == 3 and not res.stopped_early
    assert res.final.val_acc >= 0.8, res.history  # chance is 0.5
    assert res.history[0].gain is None
    assert res.history[2].gain == pytest.approx(res.history[2].val_acc - res.history[1].val_acc)
    assert res.images_per_s > 0
    rows = list(csv.DictReader((tmp_path / "history.csv").read_text().splitlines()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    assert set(rows[0]) == {"epoch", "train_acc", "train_loss", "val_acc", "val_loss", "gain", "seconds"}
    assert rows[0]["gain"] == "" and float(rows[2]["val_acc"]) == pytest.approx(res.final.val_acc, abs=1e-5)
    js = json.loads((tmp_path / "history.json").read_text())
    assert "validation" in js["accuracy_means"] and len(js["history"]) == 3
    assert (tmp_path / "history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "checkpoint.pt").is_file()


def test_same_seed_same_history_and_resume_continues_exactly(ds, tmp_path):
    split = find_dataset(ds, max_per_class=30)
    cfg = ModelConfig(filters=8, dense=16)
    full = train(cfg, TrainConfig(epochs=3, seed=5), split, progress=False, log=None)
    again = train(cfg, TrainConfig(epochs=3, seed=5), split, progress=False, log=None)
    assert [m.val_loss for m in full.history] == [m.val_loss for m in again.history]
    train(cfg, TrainConfig(epochs=1, seed=5), split, out_dir=tmp_path, progress=False, log=None)
    resumed = train(cfg, TrainConfig(epochs=3, seed=5), split, out_dir=tmp_path, progress=False, log=None,
                    resume=tmp_path)
    assert [m.epoch for m in resumed.history] == [1, 2, 3]
    assert [m.val_loss for m in resumed.history] == pytest.approx([m.val_loss for m in full.history], abs=1e-6)
    with pytest.raises(CnnError, match="different model config"):
        train(ModelConfig(filters=4, dense=16), TrainConfig(epochs=3), split, progress=False, log=None,
              resume=tmp_path / "checkpoint.pt")
    with pytest.raises(CnnError, match="no checkpoint"):
        train(cfg, TrainConfig(epochs=3), split, progress=False, log=None, resume=tmp_path / "nope.pt")


def test_early_stop_when_the_gain_falls_below_the_threshold(ds):
    split = find_dataset(ds, max_per_class=20)
    res = train(ModelConfig(filters=8, dense=16), TrainConfig(epochs=6, early_stop_gain=0.5), split,
                progress=False, log=None)
    assert res.stopped_early and len(res.history) == 2
    res = train(ModelConfig(filters=8, dense=16), TrainConfig(epochs=3, early_stop_gain=0.5, early_stop_patience=5),
                split, progress=False, log=None)
    assert not res.stopped_early and len(res.history) == 3


@pytest.mark.parametrize("kw", [dict(epochs=0), dict(lr=-1.0), dict(optimizer="rmsprop"), dict(threads=0),
                                dict(augment={"spin": 1})])
def test_bad_train_configs(kw):
    with pytest.raises(CnnError):
        TrainConfig(**kw).validate()
    with pytest.raises(CnnError, match="unknown"):
        TrainConfig.from_dict({"epoch": 3})


def test_cli_config_file_flags_override_and_exports(ds, tmp_path, capsys):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("model:\n  filters: 8\n  dense: 16\ntrain:\n  epochs: 3\n  batch_size: 8\n"
                   "data:\n  max_per_class: 20\n")
    out = tmp_path / "run"
    rc = main([str(ds), "--out", str(out), "--config", str(cfg), "--epochs", "1", "--no-progress", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["epochs"] == 1
    used = json.loads((out / "config.json").read_text())
    assert used["model"]["filters"] == 8 and used["train"]["batch_size"] == 8 and used["train"]["epochs"] == 1
    for name in ("model.pt", "model.onnx", "model.ts", "model.json", "history.csv", "history.png"):
        assert (out / name).is_file(), name
    meta = json.loads((out / "model.json").read_text())
    assert meta["classes"] == ["circle", "stripes"] and meta["metrics"]["accuracy_means"] == "validation accuracy"


def test_cli_user_errors_are_one_line_and_exit_2(tmp_path, capsys):
    make_dataset(tmp_path / "one", classes=("circle",), per_class=3)
    root = make_dataset(tmp_path / "bad", classes=("circle", "stripes"), per_class=0, corrupt_per_class=3)
    make_dataset(root, classes=("stripes",), per_class=3)
    (tmp_path / "empty").mkdir()
    bad_cfg = tmp_path / "bad.yaml"
    bad_cfg.write_text("model:\n  filterz: 3\n")
    cases = [([str(tmp_path / "empty")], "empty"), ([str(tmp_path / "one")], "single class"),
             ([str(root)], "no readable training images"),
             ([str(root), "--config", str(bad_cfg)], "unknown key"),
             ([str(root), "--pool-size", "4", "--depth", "3"], "depth")]
    for argv, msg in cases:
        rc = main([*argv, "--out", str(tmp_path / "o"), "--no-progress", "--epochs", "1"])
        err = capsys.readouterr().err
        assert rc == 2, argv
        last = err.strip().splitlines()[-1]
        assert last.startswith("train: error:") and msg in last, err
        assert "Traceback" not in err


def test_a_given_model_with_the_wrong_class_count_is_a_clear_error(ds):
    from rpa_cnn.model import build_model

    split = find_dataset(ds, max_per_class=10)
    with pytest.raises(CnnError, match="2 classes"):
        train(ModelConfig(), TrainConfig(epochs=1), split, model=build_model(ModelConfig(num_classes=3)),
              progress=False, log=None)
