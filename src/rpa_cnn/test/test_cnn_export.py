"""Export: checkpoint, TorchScript and ONNX reload and agree with torch; the metadata is complete."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rpa_cnn.data import find_dataset
from rpa_cnn.errors import CnnError
from rpa_cnn.export import export
from rpa_cnn.model import ModelConfig, build_model
from rpa_cnn.synthetic import make_dataset
from rpa_cnn.train import TrainConfig, train


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    ds = make_dataset(tmp_path_factory.mktemp("ds"), classes=("circle", "stripes", "checker"), per_class=20)
    cfg = ModelConfig(filters=8, dense=32, batch_norm=True, dropout=0.3)  # BN + dropout: eval mode must be exported
    res = train(cfg, TrainConfig(epochs=1), find_dataset(ds), progress=False, log=None)
    out = tmp_path_factory.mktemp("export")
    paths = export(res.model, res.classes, res.model_config, out, metrics=res.metrics(),
                   normalisation=res.normalisation)
    return res, paths


def test_files_and_metadata(exported):
    res, paths = exported
    assert {k: p.name for k, p in paths.items()} == {"pt": "model.pt", "json": "model.json", "ts": "model.ts",
                                                   "onnx": "model.onnx"}
    meta = json.loads(paths["json"].read_text())
    assert meta["classes"] == ["checker", "circle", "stripes"]
    assert meta["input_size"] == [32, 32] and meta["channels"] == 3 and meta["color_order"] == "bgr"
    assert meta["mean"] == pytest.approx(res.normalisation["mean"]) and len(meta["std"]) == 3
    assert meta["architecture"] == "thesis_cnn" and meta["config"]["batch_norm"] is True
    assert meta["metrics"]["val_acc"] == res.final.val_acc and meta["torch_version"] == torch.__version__
    assert meta["created"]
    assert not list(paths["onnx"].parent.glob("*.data"))  # weights inside the ONNX file


def test_torch_torchscript_onnxruntime_and_checkpoint_agree(exported):
    import onnxruntime as ort

    res, paths = exported
    x = torch.randn(7, 3, 32, 32)  # a batch size not seen at export: the batch axis is dynamic
    with torch.no_grad():
        ref = res.model.eval()(x).numpy()
    ts = torch.jit.load(str(paths["ts"]))
    with torch.no_grad():
        got_ts = ts(x).numpy()
    sess = ort.InferenceSession(str(paths["onnx"]), providers=["CPUExecutionProvider"])
    got_ort = sess.run(None, {"input": x.numpy()})[0]
    ck = torch.load(paths["pt"], weights_only=False)
    m = build_model(ModelConfig.from_dict(ck["config"]))
    m.load_state_dict(ck["state_dict"])
    with torch.no_grad():
        got_pt = m.eval()(x).numpy()
    assert ref.shape == (7, 3)
    np.testing.assert_allclose(got_ts, ref, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(got_ort, ref, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(got_pt, ref, atol=1e-6)
    assert ck["classes"] == res.classes and ck["normalisation"] == res.normalisation


def test_export_refuses_a_class_count_mismatch(tmp_path):
    m = build_model(ModelConfig(filters=4, dense=8))
    with pytest.raises(CnnError, match="3 classes"):
        export(m, ["a", "b", "c"], ModelConfig().to_dict(), tmp_path, onnx=False, torchscript=False)
