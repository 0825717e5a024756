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
