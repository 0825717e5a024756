"""Export a trained classifier: checkpoint, ONNX, TorchScript and the metadata JSON beside them.

``model.json`` is what :mod:`rpa_cnn.infer` and ``cnn_node`` read: ``classes``, ``input_size``
[h, w], ``channels``, ``color_order`` ("bgr" as OpenCV decodes; "gray" for one channel),
``mean``/``std`` per channel applied to x / 255, ``architecture``, ``config``, ``metrics``,
``created`` and ``torch_version``. The ONNX file has a dynamic batch axis, input ``input``
(float32 [N, C, H, W]) and output ``logits`` [N, num_classes], weights inside the file.
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import io
import json
import logging
import os
import warnings
from pathlib import Path

from rpa_cnn.errors import CnnError

METADATA_VERSION = 1


def export(model, classes, model_cfg_dict: dict, out_dir: str | os.PathLike, metrics: dict | None = None,
           normalisation: dict | None = None, architecture: str = "thesis_cnn", input_size: int | None = None,
           channels: int | None = None, stem: str = "model", onnx: bool = True, torchscript: bool = True,
           extra: dict | None = None) -> dict[str, Path]:
    """Write ``{stem}.pt``, ``{stem}.onnx``, ``{stem}.ts`` and ``{stem}.json`` to ``out_dir``; return their paths.

    ``normalisation``: ``{"mean": [...], "std": [...]}`` (default 0 / 1, i.e. x / 255 only).
    """
    import torch

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    size = int(input_size or model_cfg_dict.get("input_size", 32))
    ch = int(channels or model_cfg_dict.get("channels", 3))
    classes = [str(c) for c in classes]
    norm = normalisation or {"mean": [0.0] * ch, "std": [1.0] * ch}
    if len(norm["mean"]) != ch or len(norm["std"]) != ch:
        raise CnnError(f"export: normalisation needs {ch} values per channel, got {norm}")
    m = copy.deepcopy(model).cpu().eval()
    with torch.no_grad():
        probe = m(torch.zeros(2, ch, size, size))
    if probe.shape != (2, len(classes)):
        raise CnnError(f"export: the model gives outputs of shape {tuple(probe.shape)} for {len(classes)} classes")
    paths = {"pt": out / f"{stem}.pt", "json": out / f"{stem}.json"}
    torch.save({"state_dict": m.state_dict(), "config": model_cfg_dict, "classes": classes,
                "architecture": architecture, "normalisation": norm}, paths["pt"])
    example = torch.rand(1, ch, size, size)
    if torchscript:
        paths["ts"] = out / f"{stem}.ts"
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ts = torch.jit.trace(m, example, check_trace=False)
        ts.save(str(paths["ts"]))
    if onnx:
        paths["onnx"] = out / f"{stem}.onnx"
        export_onnx(m, example, paths["onnx"])
    meta = {"format": "rpa_cnn", "version": METADATA_VERSION, "classes": classes, "input_size": [size, size],
            "channels": ch, "color_order": "bgr" if ch == 3 else "gray", "mean": [float(v) for v in norm["mean"]],
            "std": [float(v) for v in norm["std"]], "scale": 1.0 / 255.0, "resize": "cv2.INTER_AREA",
            "input_name": "input", "output": "logits (softmax gives probabilities)", "architecture": architecture,
            "config": model_cfg_dict, "metrics": metrics or {},
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"), "torch_version": torch.__version__,
            "files": {k: p.name for k, p in paths.items() if k != "json"}}
    if extra:
        meta.update(extra)
    paths["json"].write_text(json.dumps(meta, indent=1) + "\n")
    return paths


def export_onnx(model, example, path: str | os.PathLike) -> Path:
    """torch 2.13's dynamo exporter, weights inside the file, dynamic batch; its chatter silenced."""
    import torch

    batch = torch.export.Dim("batch", min=1, max=4096)
    buf_out, buf_err = io.StringIO(), io.StringIO()
    lg = logging.getLogger("torch.onnx")
    level = lg.level
    lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(buf_out), contextlib.redirect_stderr(buf_err):
            warnings.simplefilter("ignore")
            torch.onnx.export(model, (example,), str(path), input_names=["input"], output_names=["logits"],
                              dynamic_shapes=({0: batch},), dynamo=True, external_data=False, verbose=False)
    except Exception as exc:
        raise CnnError(f"export: ONNX export failed: {exc}\n{buf_err.getvalue()[-2000:]}") from exc
    finally:
        lg.setLevel(level)
    return Path(path)
