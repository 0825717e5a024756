"""Transfer learning: strict loading of the wheel's weights, frozen-feature head training, fine-tuning,
export + reload agreement (ONNX Runtime and TorchScript against torch). Small inputs (96 px) keep it fast."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from rpa_cnn import transfer
from rpa_cnn.errors import CnnError

SIZE = 96


@pytest.fixture(scope="module")
def weights() -> dict:
    return transfer.load_weights()


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    from rpa_cnn.data import find_dataset
    from rpa_cnn.synthetic import make_dataset

    root = tmp_path_factory.mktemp("transferdata")
    make_dataset(root, classes=("circle", "stripes", "checker"), per_class=30, size=SIZE, seed=5)
    return find_dataset(root, seed=0)


@pytest.fixture(scope="module")
def trained(split, weights, tmp_path_factory):
    out = tmp_path_factory.mktemp("transferrun")
    cfg = transfer.TransferConfig(input_size=SIZE, epochs=15, seed=0)
    res, paths = transfer.train_split(split, cfg, out, progress=False, weights=weights, log=None)
    return res, paths, out


# ---------------------------------------------------------------- strict loading

def test_wheel_weights_load_strictly_into_the_model(weights):
    assert len(weights) == 296 and weights["_fc.weight"].shape == (1000, 1280)
    net = transfer.build_backbone(SIZE, weights=weights)
    assert torch.equal(net.state_dict()["_blocks.15._project_conv.weight"], weights["_blocks.15._project_conv.weight"])


def test_missing_key_is_caught(weights):
    bad = dict(weights)
    del bad["_blocks.3._bn1.running_var"]
    with pytest.raises(CnnError, match=r"1 missing key\(s\): _blocks.3._bn1.running_var"):
        transfer.build_backbone(SIZE, weights=bad)


def test_unexpected_key_is_caught(weights):
    bad = dict(weights, **{"_blocks.16._expand_conv.weight": torch.zeros(1)})
    with pytest.raises(CnnError, match=r"unexpected key\(s\): _blocks.16._expand_conv.weight"):
        transfer.build_backbone(SIZE, weights=bad)


def test_shape_mismatch_is_caught(weights):
    bad = dict(weights, **{"_conv_stem.weight": torch.zeros(16, 3, 3, 3)})
    with pytest.raises(CnnError, match=r"shape mismatch.*_conv_stem.weight \(16, 3, 3, 3\) != \(32, 3, 3, 3\)"):
        transfer.build_backbone(SIZE, weights=bad)


def test_the_package_loader_would_not_have_caught_it(weights):
    """The reason for loading strictly: strict=False takes a state dict with a key missing silently."""
    from efficientnet_lite_pytorch import EfficientNet

    bad = dict(weights)
    del bad["_conv_head.weight"]
    ret = EfficientNet.from_name("efficientnet-lite0").load_state_dict(bad, strict=False)
    assert ret.missing_keys == ["_conv_head.weight"]          # no exception: a half-random network


def test_corrupt_and_truncated_files_are_clear_errors(tmp_path):
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a torch file at all" * 10)
    with pytest.raises(CnnError, match="cannot read pretrained weights"):
        transfer.load_weights(junk)
    cut = tmp_path / "cut.pth"
    cut.write_bytes(transfer.weights_path().read_bytes()[:100_000])
    with pytest.raises(CnnError, match="cannot read pretrained weights"):
        transfer.load_weights(cut)
    with pytest.raises(CnnError, match="not found"):
        transfer.load_weights(tmp_path / "nope.pth")
    other = tmp_path / "other.pth"
    torch.save({"_conv_stem.weight": torch.zeros(32, 3, 3, 3)}, other)
    with pytest.raises(CnnError, match="295 missing key"):
        transfer.build_backbone(SIZE, weights=other)


# ---------------------------------------------------------------- training

def test_frozen_head_reaches_well_above_chance_and_the_backbone_stays(trained, weights, split):
    res, _, out = trained
    assert res.classes == ["checker", "circle", "stripes"]
    assert [h.phase for h in res.history] == ["head"] * 15
    assert res.final_val_acc >= 0.85, [round(h.val_acc, 3) for h in res.history]   # chance is 1/3
    sd = res.model.state_dict()
    assert torch.equal(sd["blocks.15._project_conv.weight"], weights["_blocks.15._project_conv.weight"])
    assert torch.equal(sd["top.1.running_mean"], weights["_bn1.running_mean"])
    hist = json.loads((out / "history.json").read_text())["history"]
    assert len(hist) == 15 and hist[0]["gain"] is None
    assert (out / "history.png").is_file()


def test_fine_tuning_trains_only_the_last_blocks(split, weights):
    cfg = transfer.TransferConfig(input_size=SIZE, epochs=2, fine_tune_blocks=1, fine_tune_epochs=1)
    res, paths = transfer.train_split(split, cfg, None, progress=False, weights=weights, log=None)
    assert paths == {}
    assert [h.phase for h in res.history] == ["head", "head", "fine_tune"]
    sd = res.model.state_dict()
    assert not torch.equal(sd["blocks.15._project_conv.weight"], weights["_blocks.15._project_conv.weight"])
    assert torch.equal(sd["blocks.14._project_conv.weight"], weights["_blocks.14._project_conv.weight"])
    assert torch.equal(sd["blocks.15._bn1.running_var"], weights["_blocks.15._bn1.running_var"])  # BN frozen


def test_bad_transfer_config_is_a_clear_error():
    with pytest.raises(CnnError, match="fine_tune_blocks"):
        transfer.TransferConfig(fine_tune_blocks=17).validate()
    with pytest.raises(CnnError, match="unknown transfer option"):
        transfer.TransferConfig.from_dict({"filters": 64})


# ---------------------------------------------------------------- export and reload

def test_export_reload_agrees_onnx_torchscript_and_torch(trained, split):
    from rpa_cnn.data import to_tensor
    from rpa_cnn.infer import Classifier

    res, paths, _ = trained
    assert {"pt", "onnx", "ts", "json"} <= set(paths)
    meta = json.loads(Path(paths["json"]).read_text())
    assert meta["architecture"] == "efficientnet_lite0" and meta["input_size"] == [SIZE, SIZE]
    assert meta["color_order"] == "bgr"
    assert meta["mean"] == pytest.approx([0.406, 0.456, 0.485])
    assert meta["std"] == pytest.approx([0.225, 0.224, 0.229])
    x, _ = split.arrays("val", SIZE, 3)
    with torch.no_grad():
        ref = torch.softmax(res.model(to_tensor(x, meta["mean"], meta["std"])), 1).numpy()
    for backend, path in (("onnxruntime", paths["onnx"]), ("torch", paths["ts"])):
        clf = Classifier.load(path, backend=backend)
        got = np.array([[p for _, _, p in sorted(clf.classify(img, top_k=3))] for img in x])
        assert np.abs(got - ref).max() < 1e-4, backend
        # a larger frame is resized by the classifier exactly as the training data was
        big = np.repeat(np.repeat(x[0], 3, axis=0), 3, axis=1)
        assert clf.classify(big)[0][0] == int(ref[0].argmax()) or ref[0].max() < 0.6
    again = transfer.load_checkpoint(paths["pt"])
    with torch.no_grad():
        assert torch.allclose(torch.softmax(again(to_tensor(x, meta["mean"], meta["std"])), 1),
                              torch.from_numpy(ref), atol=1e-6)


# ---------------------------------------------------------------- the train CLI hook

def test_train_cli_backbone(split, tmp_path, capsys):
    from rpa_cnn import cli

    out = tmp_path / "run"
    assert cli.main([split.root, "--out", str(out), "--backbone", "efficientnet_lite0", "--input-size", str(SIZE),
                     "--epochs", "3", "--no-progress", "--no-export"]) == 0
    assert "efficientnet_lite0 (frozen features, 96 px)" in capsys.readouterr().out
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["transfer"]["epochs"] == 3 and cfg["model"]["architecture"] == "efficientnet_lite0"
    assert len(json.loads((out / "history.json").read_text())["history"]) == 3
    # thesis-CNN knobs do not apply to the backbone: one line, exit 2
    assert cli.main([split.root, "--out", str(out), "--backbone", "efficientnet_lite0", "--filters", "64"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "filters" in err[0]


def test_train_cli_backbone_honours_every_training_flag(split, tmp_path, capsys):
    """Issue 24: --optimizer, --no-augment, --early-stop-gain/--early-stop-patience, --steps-per-epoch and
    --restore-best were silently ignored with --backbone; now each is used and recorded in config.json."""
    from rpa_cnn import cli

    out = tmp_path / "flags"
    base = [split.root, "--backbone", "efficientnet_lite0", "--input-size", str(SIZE), "--no-progress"]
    # an early-stop gain of 0.5 cannot be met after the first epoch: the head phase stops after epoch 2 of 6
    assert cli.main([*base, "--out", str(out), "--epochs", "6", "--early-stop-gain", "0.5", "--optimizer", "sgd",
                     "--steps-per-epoch", "2", "--restore-best", "--no-augment", "--lr", "0.05"]) == 0
    capsys.readouterr()
    cfg = json.loads((out / "config.json").read_text())["transfer"]
    assert cfg["optimizer"] == "sgd" and cfg["early_stop_gain"] == 0.5 and cfg["early_stop_patience"] == 1
    assert cfg["steps_per_epoch"] == 2 and cfg["restore_best"] is True and cfg["augment"] is False
    hist = json.loads((out / "history.json").read_text())["history"]
    assert len(hist) == 2
    meta = json.loads((out / "model.json").read_text())
    best = max(hist, key=lambda h: h["val_acc"])
    assert meta["metrics"]["stopped_early"] is True and meta["metrics"]["restored_epoch"] == best["epoch"]
    assert meta["metrics"]["val_acc"] == best["val_acc"]
    # the exported model really is the best epoch's: its validation accuracy, measured here
    from rpa_cnn.infer import Classifier

    clf = Classifier.load(out / "model.onnx")
    x, y = split.arrays("val", SIZE, 3)
    acc = float(np.mean([clf.classify(img)[0][0] == int(t) for img, t in zip(x, y, strict=True)]))
    assert acc == pytest.approx(best["val_acc"], abs=1e-9)
    # options that cannot apply are refused in one line
    bad_cfg = tmp_path / "cfg.yaml"
    bad_cfg.write_text("train: {normalise: none}\n")
    for extra, needle in ((["--augment"], "augmentation does not apply"), (["--channels", "1"], "channels 1"),
                          (["--config", str(bad_cfg)], "normalise does not apply")):
        assert cli.main([*base, "--out", str(tmp_path / "x"), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err


def test_steps_per_epoch_and_optimizer_in_the_fit():
    gen = torch.Generator().manual_seed(0)
    batches = list(transfer._batches(10, 4, None, gen))
    assert [len(b) for b in batches] == [4, 4, 2] and sorted(torch.cat(batches).tolist()) == list(range(10))
    batches = list(transfer._batches(10, 4, 5, gen))  # 5 steps: past one pass, into a new permutation
    assert [len(b) for b in batches] == [4, 4, 2, 4, 4]
    with pytest.raises(CnnError, match="optimizer must be one of"):
        transfer.TransferConfig(optimizer="lbfgs").validate()
