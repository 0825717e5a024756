"""Dataset discovery, the seeded split, the decode cache, corrupt files, augmentation, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from rpa_cnn.data import Augment, batches, channel_stats, find_dataset, to_tensor
from rpa_cnn.errors import CnnError
from rpa_cnn.synthetic import make_dataset


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("ds"), classes=("circle", "stripes", "checker"), per_class=20)


def test_class_folders_and_a_deterministic_stratified_split(ds):
    a = find_dataset(ds, seed=3)
    b = find_dataset(ds, seed=3)
    c = find_dataset(ds, seed=4)
    assert a.classes == ["checker", "circle", "stripes"]
    assert a.train == b.train and a.val == b.val
    assert a.val != c.val
    assert a.counts() == {"train": {k: 16 for k in a.classes}, "val": {k: 4 for k in a.classes}}
    assert not {s.path for s in a.train} & {s.path for s in a.val}


def test_kaggle_petimages_wrapper_and_train_validation_trees(tmp_path):
    make_dataset(tmp_path / "kaggle" / "PetImages", classes=("circle", "square"), per_class=5)
    (tmp_path / "kaggle" / "PetImages" / "circle" / "Thumbs.db").write_bytes(b"x")
    s = find_dataset(tmp_path / "kaggle")
    assert s.classes == ["circle", "square"] and len(s.train) + len(s.val) == 10
    make_dataset(tmp_path / "tv" / "train", classes=("circle", "square"), per_class=6, seed=1)
    make_dataset(tmp_path / "tv" / "validation", classes=("circle", "square"), per_class=2, seed=2)
    s = find_dataset(tmp_path / "tv")
    assert s.counts() == {"train": {"circle": 6, "square": 6}, "val": {"circle": 2, "square": 2}}
    s = find_dataset(tmp_path / "tv" / "train", val_dir=tmp_path / "tv" / "validation")
    assert len(s.val) == 4
    make_dataset(tmp_path / "other", classes=("circle", "cross"), per_class=2)
    with pytest.raises(CnnError, match="must match"):
        find_dataset(tmp_path / "tv" / "train", val_dir=tmp_path / "other")


def test_max_per_class_limits_training_only(ds):
    full = find_dataset(ds)
    small = find_dataset(ds, max_per_class=5)
    assert small.val == full.val
    assert all(n == 5 for n in small.counts()["train"].values())


def test_decode_cache_is_one_uint8_array_and_decodes_once(ds, monkeypatch):
    from rpa_cnn import data

    s = find_dataset(ds)
    x, y = s.arrays("train", 32)
    assert x.dtype == np.uint8 and x.shape == (48, 32, 32, 3) and y.shape == (48,)
    calls = []
    monkeypatch.setattr(data, "decode", lambda *a: calls.append(a))
    x2, _ = s.arrays("train", 32)
    assert not calls and np.array_equal(x, x2)
    monkeypatch.undo()
    xm, _ = s.arrays("val", 24, channels=1)
    assert xm.shape == (12, 24, 24, 1)


def test_corrupt_files_are_skipped_counted_and_reported(tmp_path):
    root = make_dataset(tmp_path, classes=("circle", "stripes"), per_class=10, corrupt_per_class=2)
    (root / "circle" / "empty.png").write_bytes(b"")
    s = find_dataset(root)
    x, _ = s.arrays("train", 32)
    xv, _ = s.arrays("val", 32)
    assert len(x) + len(xv) == 20
    assert len(s.skipped) == 5
    assert {sk.reason for sk in s.skipped} == {"not a decodable image", "empty file"}
    assert "skipped 5 unreadable" in s.report()


def test_clear_errors_for_empty_single_class_and_all_corrupt(tmp_path):
    with pytest.raises(CnnError, match="does not exist"):
        find_dataset(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CnnError, match="empty"):
        find_dataset(tmp_path / "empty")
    (tmp_path / "noimg" / "a").mkdir(parents=True)
    (tmp_path / "noimg" / "b").mkdir(parents=True)
    (tmp_path / "noimg" / "a" / "x.txt").write_text("x")
    with pytest.raises(CnnError, match="no images"):
        find_dataset(tmp_path / "noimg")
    make_dataset(tmp_path / "one", classes=("circle",), per_class=4)
    (tmp_path / "one" / "dogs").mkdir()
    (tmp_path / "one" / "dogs" / "notes.txt").write_text("not an image")
    with pytest.raises(CnnError, match=r"single class with images \(circle\); folder\(s\) dogs hold no images"):
        find_dataset(tmp_path / "one")
    root = make_dataset(tmp_path / "bad", classes=("circle", "stripes"), per_class=0, corrupt_per_class=3)
    make_dataset(root, classes=("stripes",), per_class=3)
    s = find_dataset(root)
    _, ytr = s.arrays("train", 32)
    _, yva = s.arrays("val", 32)
    with pytest.raises(CnnError, match="no readable training images for class"):
        s.check_usable(ytr, yva)


def test_augment_keeps_shape_changes_pixels_and_is_seeded(ds):
    x, _ = find_dataset(ds).arrays("train", 32)
    aug = Augment()
    a = aug(x[:8], np.random.default_rng(0))
    b = aug(x[:8], np.random.default_rng(0))
    assert a.shape == x[:8].shape and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, x[:8])
    ident = Augment(0, 0, 0, 0, flip=False)(x[:4], np.random.default_rng(0))
    assert np.array_equal(ident, x[:4])
    flip = Augment(0, 0, 0, 0, flip=True)
    m = flip.matrices(200, 32, np.random.default_rng(0))
    assert 50 < int((m[:, 0, 0] < 0).sum()) < 150
    with pytest.raises(CnnError):
        Augment.from_dict({"rotation": 3})


def test_batches_and_tensor_normalisation():
    x = np.full((10, 4, 4, 3), 255, np.uint8)
    y = np.arange(10)
    got = list(batches(x, y, 4, np.random.default_rng(0)))
    assert [len(b[1]) for b in got] == [4, 4, 2]
    assert sorted(np.concatenate([b[1] for b in got])) == list(range(10))
    assert sum(len(b[1]) for b in batches(x, y, 4, np.random.default_rng(0), n_batches=7)) == 28
    t = to_tensor(x[:2], [0.5] * 3, [0.25] * 3)
    assert tuple(t.shape) == (2, 3, 4, 4) and float(t.max()) == pytest.approx(2.0)
    mean, std = channel_stats(x)
    assert mean == [1.0, 1.0, 1.0] and std == [1e-3] * 3
