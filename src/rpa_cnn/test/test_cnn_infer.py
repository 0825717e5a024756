"""Classifier: both backends, the same preprocessing as training, ROI, mono8, clear errors."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
import torch

from rpa_cnn.data import decode, find_dataset, to_tensor
from rpa_cnn.errors import CnnError
from rpa_cnn.export import export
from rpa_cnn.infer import Classifier
from rpa_cnn.model import ModelConfig
from rpa_cnn.synthetic import make_dataset
from rpa_cnn.train import TrainConfig, train


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    ds = make_dataset(tmp_path_factory.mktemp("ds"), classes=("circle", "stripes"), per_class=60, size=48)
    split = find_dataset(ds)
    res = train(ModelConfig(), TrainConfig(epochs=3), split, progress=False, log=None)
    out = tmp_path_factory.mktemp("model")
    export(res.model, res.classes, res.model_config, out, metrics=res.metrics(), normalisation=res.normalisation)
    return res, split, out


@pytest.mark.parametrize("backend", ["onnxruntime", "torch"])
def test_classify_matches_training_preprocessing_and_torch(run, backend):
    res, split, out = run
    clf = Classifier.load(out / ("model.onnx" if backend == "onnxruntime" else "model.ts"), backend=backend)
    assert clf.classes == ["circle", "stripes"] and clf.input_size == (32, 32)
    correct = 0
    for s in split.val[:20]:
        img = cv2.imread(s.path)
        assert img.shape == (48, 48, 3)
        top = clf.classify(img, top_k=2)
        assert sorted(t[0] for t in top) == [0, 1] and top[0][2] >= top[1][2]
        assert sum(t[2] for t in top) == pytest.approx(1.0, abs=1e-6)
        x = to_tensor(decode(s.path, 32, 3)[0][None], res.normalisation["mean"], res.normalisation["std"])
        with torch.no_grad():
            p = torch.softmax(res.model(x), 1)[0].numpy()
        assert top[0][2] == pytest.approx(float(p.max()), abs=1e-5)
        assert top[0][1] == clf.classes[int(p.argmax())]
        correct += top[0][0] == s.label
    assert correct >= 16  # the model learned the set; chance is 10 / 20


def test_batch_roi_mono_and_top_k(run):
    _, split, out = run
    clf = Classifier.load(out)  # a folder: its model.onnx
    imgs = [cv2.imread(s.path) for s in split.val[:5]]
    one = [clf.classify(im) for im in imgs]
    many = clf.classify_batch(imgs)
    for a, b in zip(one, many, strict=True):
        assert a[0][:2] == b[0][:2] and a[0][2] == pytest.approx(b[0][2], abs=1e-6)
    frame = np.zeros((480, 640, 3), np.uint8)
    frame[100:148, 200:248] = imgs[0]
    got = clf.classify(frame, roi=(200, 100, 48, 48))
    assert got[0][0] == one[0][0][0] and got[0][2] == pytest.approx(one[0][0][2], abs=1e-6)
    mono = cv2.cvtColor(imgs[0], cv2.COLOR_BGR2GRAY)
    assert len(clf.classify(mono, top_k=5)) == 2  # capped at the class count
    assert len(clf.classify(mono[:, :, None])) == 1


def test_bad_images_and_rois_are_cnn_errors(run):
    _, _, out = run
    clf = Classifier.load(out / "model.onnx")
    img = np.zeros((40, 40, 3), np.uint8)
    for bad, msg in [(img.astype(np.float32), "uint8"), (np.zeros((4, 4, 2), np.uint8), "shape"),
                     (np.zeros((0, 4, 3), np.uint8), "empty"), ([[1, 2]], "numpy")]:
        with pytest.raises(CnnError, match=msg):
            clf.classify(bad)
    for roi in [(30, 30, 20, 20), (-1, 0, 5, 5), (0, 0, 0, 5), ("a", 0, 1, 1)]:
        with pytest.raises(CnnError, match="roi"):
            clf.classify(img, roi=roi)
    with pytest.raises(CnnError, match="top_k"):
        clf.classify(img, top_k=0)


def test_missing_or_broken_models_are_cnn_errors(run, tmp_path):
    _, _, out = run
    with pytest.raises(CnnError, match="does not exist"):
        Classifier.load(tmp_path / "none.onnx")
    shutil.copy(out / "model.onnx", tmp_path / "lonely.onnx")
    with pytest.raises(CnnError, match="no metadata"):
        Classifier.load(tmp_path / "lonely.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    shutil.copy(out / "model.json", tmp_path / "junk.json")
    with pytest.raises(CnnError, match="cannot load"):
        Classifier.load(tmp_path / "junk.onnx")
    with pytest.raises(CnnError, match="backend"):
        Classifier.load(out / "model.onnx", backend="tensorrt")
    with pytest.raises(CnnError, match=r"\.onnx"):
        Classifier.load(out / "model.ts", backend="onnxruntime")
    meta = json.loads((out / "model.json").read_text())
    meta["classes"] = ["a", "b", "c"]
    shutil.copy(out / "model.onnx", tmp_path / "wrong.onnx")
    (tmp_path / "wrong.json").write_text(json.dumps(meta))
    with pytest.raises(CnnError, match="3 classes"):
        Classifier.load(tmp_path / "wrong.onnx")
