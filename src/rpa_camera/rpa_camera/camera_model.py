"""The camera model and its camera_info YAML, the suite's one home for both.

:class:`CameraModel` is a calibrated pinhole camera (``K``, distortion ``D`` in the
``plumb_bob`` (k1, k2, p1, p2, k3), ``rational_polynomial`` or ``equidistant``
model, rectification ``R`` and projection ``P``), as in ``sensor_msgs/CameraInfo``.

The YAML is exactly what ROS ``camera_calibration_parsers`` writes and reads::

    image_width: 1280
    image_height: 720
    camera_name: sky_viper
    camera_matrix:
      rows: 3
      cols: 3
      data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]
    distortion_model: plumb_bob
    distortion_coefficients:
      rows: 1
      cols: 5
      data: [k1, k2, p1, p2, k3]
    rectification_matrix: {rows: 3, cols: 3, data: [...]}
    projection_matrix:    {rows: 3, cols: 4, data: [...]}

Extra information (board geometry, RMS error) goes in leading ``#`` comments, which
the parsers ignore. Everything here is numpy + OpenCV; no ROS import.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rpa_common.errors import read_user_file

from rpa_camera.errors import CameraInfoError

DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "equidistant")
UNDISTORT_CRITERIA = (3, 50, 1e-12)  # TermCriteria COUNT | EPS


@dataclass
class CameraModel:
    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    distortion_model: str = "plumb_bob"
    camera_name: str = "camera"
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    P: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.D = np.asarray(self.D, dtype=np.float64).reshape(-1)
        self.R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        if self.P is None:
            self.P = np.hstack([self.K, np.zeros((3, 1))])
        self.P = np.asarray(self.P, dtype=np.float64).reshape(3, 4)
        self.validate()

    # ---- construction -------------------------------------------------------------
    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, D: Any = (0, 0, 0, 0, 0),
                 camera_name: str = "camera", cx: float | None = None, cy: float | None = None) -> CameraModel:
        """Square pixels, principal point at the centre unless given, focal length from the HFOV."""
        if not (0.0 < hfov_deg < 180.0):
            raise CameraInfoError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
        fx = width / (2.0 * math.tan(math.radians(hfov_deg) / 2.0))
        cx = (width - 1) / 2.0 if cx is None else cx
        cy = (height - 1) / 2.0 if cy is None else cy
        K = np.array([[fx, 0, cx], [0, fx, cy], [0, 0, 1.0]])
        return cls(width, height, K, np.asarray(D, float), "plumb_bob", camera_name)

    def validate(self) -> None:
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise CameraInfoError(f"image size must be positive, got {self.width}x{self.height}")
        for name in ("K", "D", "R", "P"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise CameraInfoError(f"{name} holds NaN or inf")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0 or self.K[2, 2] != 1.0:
            raise CameraInfoError(f"camera matrix is not a valid pinhole K (fx, fy > 0, K[2,2] = 1): {self.K.tolist()}")
        if self.distortion_model not in DISTORTION_MODELS:
            raise CameraInfoError(f"unknown distortion model '{self.distortion_model}' "
                                  f"(known: {', '.join(DISTORTION_MODELS)})")
        n = self.D.size
        if self.distortion_model == "equidistant" and n != 4:
            raise CameraInfoError(f"equidistant distortion needs 4 coefficients, got {n}")
        if self.distortion_model == "plumb_bob" and n not in (0, 4, 5):
            raise CameraInfoError(f"plumb_bob distortion needs 5 coefficients (k1 k2 p1 p2 k3), got {n}")
        if self.distortion_model == "rational_polynomial" and n not in (8, 12, 14):
            raise CameraInfoError(f"rational_polynomial distortion needs 8 coefficients, got {n}")

    # ---- properties -----------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def hfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.fx)))

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.fy)))

    @property
    def is_fisheye(self) -> bool:
        return self.distortion_model == "equidistant"

    @property
    def dist_coeffs(self) -> np.ndarray:
        """``D`` as OpenCV wants it (5 zeros for an empty plumb_bob)."""
        return self.D if self.D.size else np.zeros(5)

    # ---- geometry ---------------------------------------------------------------------
    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project (N, 3) points in the camera optical frame to (N, 2) distorted pixels."""
        import cv2

        pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 1, 3)
        zero = np.zeros(3)
        if self.is_fisheye:
            out, _ = cv2.fisheye.projectPoints(pts, zero, zero, self.K, self.D.reshape(4, 1))
        else:
            out, _ = cv2.projectPoints(pts, zero, zero, self.K, self.dist_coeffs)
        return out.reshape(-1, 2)

    def undistort_points(self, pixels: np.ndarray, to_pixels: bool = False) -> np.ndarray:
        """Distorted pixels (N, 2) -> normalised image coordinates (N, 2), or ideal pixels
        under ``K`` with ``to_pixels``."""
        import cv2

        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        P = self.K if to_pixels else None
        if self.is_fisheye:
            out = cv2.fisheye.undistortPoints(pts, self.K, self.D.reshape(4, 1), P=P)
        else:
            # OpenCV's default is a fixed 5 iterations, visibly short with a cheap lens
            # (k1 ~ -0.25) towards the corners: iterate to convergence instead.
            out = cv2.undistortPoints(pts, self.K, self.dist_coeffs, None, None, P, UNDISTORT_CRITERIA)
        return out.reshape(-1, 2)

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same lens at another resolution (a pure resize of the image)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, :] *= sx
        K[1, :] *= sy
        K[0, 2] = (self.cx + 0.5) * sx - 0.5
        K[1, 2] = (self.cy + 0.5) * sy - 0.5
        P = self.P.copy()  # the same for the projection matrix (its Tx, Ty scale with fx, fy)
        P[0, :] *= sx
        P[1, :] *= sy
        P[0, 2] = (self.P[0, 2] + 0.5) * sx - 0.5
        P[1, 2] = (self.P[1, 2] + 0.5) * sy - 0.5
        return CameraModel(width, height, K, self.D.copy(), self.distortion_model, self.camera_name, self.R.copy(), P)

    # ---- YAML (camera_calibration_parsers format) -----------------------------------------
    def to_dict(self) -> dict[str, Any]:
        def mat(a: np.ndarray, rows: int, cols: int) -> dict[str, Any]:
            return {"rows": rows, "cols": cols, "data": [float(x) for x in np.asarray(a).reshape(-1)]}

        return {
            "image_width": int(self.width),
            "image_height": int(self.height),
            "camera_name": self.camera_name,
            "camera_matrix": mat(self.K, 3, 3),
            "distortion_model": self.distortion_model,
            "distortion_coefficients": mat(self.D, 1, int(self.D.size)),
            "rectification_matrix": mat(self.R, 3, 3),
            "projection_matrix": mat(self.P, 3, 4),
        }

    def dumps(self, comments: Mapping[str, Any] | None = None) -> str:
        """The YAML text; ``comments`` become leading ``# key: value`` lines."""
        head = "".join(f"# {k}: {v}\n" for k, v in (comments or {}).items())
        d = self.to_dict()
        lines = [f"image_width: {d['image_width']}", f"image_height: {d['image_height']}",
                 yaml.safe_dump({"camera_name": d["camera_name"]}, width=10**6).strip()]
        for key in ("camera_matrix", "distortion_model", "distortion_coefficients",
                    "rectification_matrix", "projection_matrix"):
            v = d[key]
            if isinstance(v, str):
                lines.append(f"{key}: {v}")
                continue
            data = ", ".join(_num(x) for x in v["data"])
            lines += [f"{key}:", f"  rows: {v['rows']}", f"  cols: {v['cols']}", f"  data: [{data}]"]
        return head + "\n".join(lines) + "\n"

    def save(self, path: str | Path, comments: Mapping[str, Any] | None = None) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.dumps(comments))
        return path

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "camera_info") -> CameraModel:
        if not isinstance(d, Mapping):
            raise CameraInfoError(f"{source}: not a camera_info mapping")
        missing = [k for k in ("image_width", "image_height", "camera_matrix") if k not in d]
        if missing:
            raise CameraInfoError(f"{source}: missing {', '.join(missing)}")

        def mat(key: str, rows: int, cols: int | None, default: Any = None) -> np.ndarray | None:
            if key not in d or d[key] is None:
                return default
            v = d[key]
            data = v.get("data") if isinstance(v, Mapping) else v
            try:
                arr = np.asarray(data, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise CameraInfoError(f"{source}: {key} data is not a list of numbers") from None
            if cols is not None and arr.size != rows * cols:
                raise CameraInfoError(f"{source}: {key} needs {rows * cols} numbers, got {arr.size}")
            return arr.reshape(rows, cols) if cols is not None else arr

        try:
            width, height = int(d["image_width"]), int(d["image_height"])
        except (TypeError, ValueError):
            raise CameraInfoError(f"{source}: image_width/image_height must be integers") from None
        return cls(
            width=width, height=height,
            K=mat("camera_matrix", 3, 3),
            D=mat("distortion_coefficients", 1, None, np.zeros(5)),
            distortion_model=str(d.get("distortion_model", "plumb_bob")),
            camera_name=str(d.get("camera_name", "camera")),
            R=mat("rectification_matrix", 3, 3, np.eye(3)),
            P=mat("projection_matrix", 3, 4, None),
        )

    @classmethod
    def loads(cls, text: str, source: str = "camera_info") -> CameraModel:
        try:
            d = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise CameraInfoError(f"{source}: not valid YAML ({exc.__class__.__name__})") from None
        return cls.from_dict(d, source)

    @classmethod
    def load(cls, path: str | Path) -> CameraModel:
        path = Path(path)
        return cls.loads(read_user_file(path, "camera_info file", CameraInfoError), str(path))

    # ---- sensor_msgs/CameraInfo fields (duck-typed: no ROS import here) --------------------
    def to_msg_fields(self) -> dict[str, Any]:
        return {
            "width": int(self.width), "height": int(self.height),
            "distortion_model": self.distortion_model,
            "d": [float(x) for x in self.D], "k": [float(x) for x in self.K.reshape(-1)],
            "r": [float(x) for x in self.R.reshape(-1)], "p": [float(x) for x in self.P.reshape(-1)],
        }

    def fill_msg(self, msg: Any) -> Any:
        """Fill a ``sensor_msgs/CameraInfo`` (header left to the caller)."""
        for k, v in self.to_msg_fields().items():
            setattr(msg, k, v)
        return msg

    @classmethod
    def from_msg(cls, msg: Any, camera_name: str = "camera") -> CameraModel:
        """From a ``sensor_msgs/CameraInfo``; raises :class:`CameraInfoError` for NaN, zero K, etc."""
        k = np.asarray(msg.k, dtype=np.float64)
        if k.size != 9 or not np.any(k):
            raise CameraInfoError("CameraInfo has no camera matrix (K is empty or all zero)")
        p = np.asarray(msg.p, dtype=np.float64)
        return cls(int(msg.width), int(msg.height), k.reshape(3, 3), np.asarray(msg.d, dtype=np.float64),
                   msg.distortion_model or "plumb_bob", camera_name,
                   np.asarray(msg.r, dtype=np.float64).reshape(3, 3) if np.any(msg.r) else np.eye(3),
                   p.reshape(3, 4) if p.size == 12 and np.any(p) else None)


def _num(x: float) -> str:
    """Shortest text that reads back to the same double; integers without a point (as yaml-cpp
    writes them), and exponents with a point in the mantissa (``1.0e-05``), which YAML 1.1
    readers such as PyYAML need to see a float rather than a string."""
    x = float(x)
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    s = repr(x)
    if "e" in s:
        mant, exp = s.split("e")
        if "." not in mant:
            mant += ".0"
        if exp[0] not in "+-":
            exp = "+" + exp
        s = f"{mant}e{exp}"
    return s
