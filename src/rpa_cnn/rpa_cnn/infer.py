"""In-process classification with an exported model (ONNX Runtime or TorchScript).

Preprocessing is identical to training: the image (BGR uint8, or mono8) is cropped to the
ROI, converted to the model's channels, resized with ``cv2.INTER_AREA`` to the input size,
scaled by 1/255 and normalised with the metadata's per-channel mean/std.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np

from rpa_cnn.errors import CnnError

BACKENDS = ("onnxruntime", "torch")


def find_metadata(model_path: Path) -> Path:
    for cand in (model_path.with_suffix(".json"), model_path.parent / "model.json"):
        if cand.is_file():
            return cand
    raise CnnError(f"model {model_path}: no metadata beside it ({model_path.with_suffix('.json').name} or model.json)",
                   kind="model_metadata")


def load_metadata(path: str | os.PathLike) -> dict:
    p = Path(path)
    try:
        meta = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise CnnError(f"model metadata {p}: cannot read it ({exc})", kind="model_metadata") from None
    if not isinstance(meta, dict):
        raise CnnError(f"model metadata {p}: not a JSON object", kind="model_metadata")
    for key in ("classes", "input_size", "channels", "mean", "std"):
        if key not in meta:
            raise CnnError(f"model metadata {p}: missing {key!r}", kind="model_metadata")
    if len(meta["mean"]) != meta["channels"] or len(meta["std"]) != meta["channels"]:
        raise CnnError(f"model metadata {p}: mean/std need one value per channel", kind="model_metadata")
    return meta


class Classifier:
    """A loaded classifier: ``.classes``, ``.input_size`` (h, w), ``.metadata``, ``.classify()``."""

    def __init__(self, run, metadata: dict, backend: str, model_path: Path) -> None:
        self._run = run
        self.metadata = metadata
        self.backend = backend
        self.model_path = model_path
        self.classes: list[str] = list(metadata["classes"])
        h, w = metadata["input_size"]
        self.input_size: tuple[int, int] = (int(h), int(w))
        self.channels = int(metadata["channels"])
        std = np.asarray(metadata["std"], np.float32)
        self._scale = (1.0 / (255.0 * std)).astype(np.float32)
        self._shift = (np.asarray(metadata["mean"], np.float32) / std).astype(np.float32)

    @classmethod
    def load(cls, model_path: str | os.PathLike, backend: str = "onnxruntime", threads: int = 1) -> Classifier:
        """Load ``model_path`` (.onnx or .ts; a folder means its model.onnx / model.ts) with ``backend``."""
        if backend not in BACKENDS:
            raise CnnError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}", kind="model_backend")
        if not isinstance(threads, int) or threads < 1:
            raise CnnError(f"threads must be a positive integer, got {threads!r}")
        p = Path(model_path).expanduser()
        if p.is_dir():
            p = p / ("model.onnx" if backend == "onnxruntime" else "model.ts")
        if not p.is_file():
            raise CnnError(f"model {p} does not exist", kind="model_missing")
        meta = load_metadata(find_metadata(p))
        if backend == "onnxruntime":
            if p.suffix != ".onnx":
                raise CnnError(f"backend onnxruntime needs a .onnx model, got {p.name}", kind="model_backend")
            run = _ort_runner(p, threads)
        else:
            if p.suffix not in (".ts", ".pt2", ".jit"):
                raise CnnError(f"backend torch needs a TorchScript .ts model, got {p.name}", kind="model_backend")
            run = _torch_runner(p, threads)
        clf = cls(run, meta, backend, p)
        clf._check(run)
        return clf

    def _check(self, run) -> None:
        h, w = self.input_size
        try:
            out = run(np.zeros((1, self.channels, h, w), np.float32))
        except Exception as exc:
            raise CnnError(f"model {self.model_path}: does not run on a {self.channels}x{h}x{w} input "
                           f"({exc})", kind="model_mismatch") from None
        if out.shape != (1, len(self.classes)):
            raise CnnError(f"model {self.model_path}: gives {out.shape[-1]} outputs but the metadata lists "
                           f"{len(self.classes)} classes", kind="model_mismatch")

    def preprocess(self, image, roi=None) -> np.ndarray:
        """One image -> float32 [C, H, W] normalised as in training."""
        import cv2

        image = _checked_image(image)
        if roi is not None:
            image = _crop(image, roi)
        if image.ndim == 3 and image.shape[2] == 4:
            image = image[:, :, :3]
        if self.channels == 3 and image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        elif self.channels == 1 and image.ndim == 3:
            image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_BGR2GRAY)
        h, w = self.input_size
        if image.shape[:2] != (h, w):
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        if image.ndim == 2:
            image = image[:, :, None]
        x = image.astype(np.float32) * self._scale - self._shift
        return x.transpose(2, 0, 1)

    def probabilities(self, batch: np.ndarray) -> np.ndarray:
        logits = self._run(np.ascontiguousarray(batch, np.float32)).astype(np.float64)
        logits -= logits.max(1, keepdims=True)
        e = np.exp(logits)
        return e / e.sum(1, keepdims=True)

    def _top(self, p: np.ndarray, top_k: int) -> list[tuple[int, str, float]]:
        k = max(1, min(int(top_k), len(self.classes)))
        idx = np.argsort(-p, kind="stable")[:k]
        return [(int(i), self.classes[i], float(p[i])) for i in idx]

    def classify(self, image, roi=None, top_k: int = 1) -> list[tuple[int, str, float]]:
        """[(class id, label, probability)] best first, ``top_k`` long (capped at the class count)."""
        if not isinstance(top_k, int | np.integer) or top_k < 1:
            raise CnnError(f"top_k must be a positive integer, got {top_k!r}")
        p = self.probabilities(self.preprocess(image, roi)[None])[0]
        return self._top(p, top_k)

    def classify_batch(self, images, rois=None, top_k: int = 1) -> list[list[tuple[int, str, float]]]:
        """``classify`` for many images in one forward pass."""
        if len(images) == 0:
            return []
        rois = rois if rois is not None else [None] * len(images)
        if len(rois) != len(images):
            raise CnnError(f"classify_batch: {len(rois)} rois for {len(images)} images")
        batch = np.stack([self.preprocess(im, r) for im, r in zip(images, rois, strict=True)])
        return [self._top(p, top_k) for p in self.probabilities(batch)]


def _checked_image(image) -> np.ndarray:
    """``image`` if it is a non-empty uint8 HxW, HxWx3 or HxWx4 array (HxWx1 becomes HxW), else a CnnError."""
    if not isinstance(image, np.ndarray):
        raise CnnError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise CnnError(f"image must be uint8 (bgr8 or mono8), got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (3, 4))):
        raise CnnError(f"image must be HxW (mono8), HxWx3 (bgr8) or HxWx4, got shape {image.shape}")
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise CnnError(f"image is empty (shape {image.shape})")
    return image


def _crop(image: np.ndarray, roi) -> np.ndarray:
    """The (x, y, width, height) region of ``image``; a CnnError unless it lies inside."""
    try:
        x, y, w, h = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise CnnError(f"roi must be (x, y, width, height), got {roi!r}") from None
    H, W = image.shape[:2]
    if w < 1 or h < 1 or x < 0 or y < 0 or x + w > W or y + h > H:
        raise CnnError(f"roi {(x, y, w, h)} is not inside the {W}x{H} image")
    return image[y:y + h, x:x + w]


def _ort_runner(path: Path, threads: int):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.log_severity_level = 3
    try:
        sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as exc:
        raise CnnError(f"model {path}: ONNX Runtime cannot load it ({str(exc).splitlines()[0][:300]})",
                       kind="model_unreadable") from None
    name = sess.get_inputs()[0].name

    def run(x: np.ndarray) -> np.ndarray:
        return sess.run(None, {name: x})[0]

    run.session = sess  # type: ignore[attr-defined]
    return run


def _torch_runner(path: Path, threads: int):
    import torch

    torch.set_num_threads(threads)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            mod = torch.jit.load(str(path), map_location="cpu").eval()
    except Exception as exc:
        raise CnnError(f"model {path}: TorchScript cannot load it ({str(exc).splitlines()[0][:300]})",
                       kind="model_unreadable") from None

    def run(x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return mod(torch.from_numpy(x)).numpy()

    run.module = mod  # type: ignore[attr-defined]
    return run
