"""Camera optics: field of view, ground sampling distance and the ground footprint of a frame.

Equation numbers are those of the thesis, chapter 4:

- Eq 4.1  aspect = H_pix / V_pix
- Eq 4.2  FOV_V = 2 atan(tan(FOV_H / 2) / aspect)
- Eq 4.3  GSD_H = 2 tan(FOV_H / (2 H_pix)) R
- Eq 4.4  GSD_V = 2 tan(FOV_V / (2 V_pix)) R / cos(theta_look)
- Eq 4.6  GSD_avg = sqrt(GSD_H GSD_V)   (the thesis prints a "+" under the root; see README)

``R`` is the slant range from the aircraft to the target, ``sqrt(h^2 + GR^2)`` for a height
``h`` above the target and a ground range ``GR``; ``theta_look`` is the look angle from nadir,
``atan(GR / h)`` when the camera points at the target, or a fixed gimbal angle.

Everything is numpy-vectorised: altitudes and ground ranges broadcast against each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rpa_sensor_quality import errors as chk
from rpa_sensor_quality.errors import SensorQualityError


@dataclass(frozen=True)
class Camera:
    """A frame camera as the GSD model sees it: pixel counts and the horizontal field of view."""

    width_px: int
    height_px: int
    hfov_deg: float
    camera_id: str = ""
    name: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "width_px", chk.pixels("image width (H_pix)", self.width_px))
        object.__setattr__(self, "height_px", chk.pixels("image height (V_pix)", self.height_px))
        object.__setattr__(self, "hfov_deg", chk.fov_deg("hfov_deg", self.hfov_deg))

    @classmethod
    def from_sensor(cls, width_px: int, height_px: int, sensor_width_mm: float, focal_length_mm: float,
                    **meta: str) -> Camera:
        """HFOV from the sensor width and the (true, not 35 mm-equivalent) focal length, as Pix4D and QGC do."""
        w = chk.positive("sensor_width_mm", sensor_width_mm)
        f = chk.positive("focal_length_mm", focal_length_mm)
        return cls(width_px, height_px, math.degrees(2.0 * math.atan(w / (2.0 * f))), **meta)

    @classmethod
    def from_intrinsics(cls, width_px: int, height_px: int, fx_px: float, **meta: str) -> Camera:
        """HFOV = 2 atan(W / (2 fx)), from a calibration's focal length in pixels."""
        w = chk.pixels("image width (H_pix)", width_px)
        fx = chk.positive("fx (camera_matrix[0])", fx_px)
        return cls(w, height_px, math.degrees(2.0 * math.atan(w / (2.0 * fx))), **meta)

    @property
    def aspect(self) -> float:
        """Eq 4.1."""
        return self.width_px / self.height_px

    @property
    def vfov_deg(self) -> float:
        """Eq 4.2."""
        half = math.radians(self.hfov_deg) / 2.0
        return math.degrees(2.0 * math.atan(math.tan(half) / self.aspect))

    @property
    def gsd_h_per_m(self) -> float:
        """GSD_H per metre of slant range (Eq 4.3 without R)."""
        return 2.0 * math.tan(math.radians(self.hfov_deg) / (2.0 * self.width_px))

    @property
    def gsd_v_per_m(self) -> float:
        """GSD_V per metre of slant range at nadir (Eq 4.4 without R / cos)."""
        return 2.0 * math.tan(math.radians(self.vfov_deg) / (2.0 * self.height_px))

    def describe(self) -> str:
        label = self.camera_id or "explicit camera"
        return (f"{label}: {self.width_px} x {self.height_px} px, HFOV {self.hfov_deg:.2f} deg, "
                f"VFOV {self.vfov_deg:.2f} deg")


@dataclass(frozen=True)
class Geometry:
    """Slant range and look angle for aircraft positions (arrays broadcast from the inputs)."""

    altitude_m: np.ndarray
    ground_range_m: np.ndarray
    slant_range_m: np.ndarray
    look_angle_rad: np.ndarray

    @property
    def look_angle_deg(self) -> np.ndarray:
        return np.degrees(self.look_angle_rad)


def geometry(altitude_m: object, ground_range_m: object = 0.0, look_angle_deg: float | None = None) -> Geometry:
    """Validate a position (height above the target > 0, ground range >= 0) and derive R and theta.

    ``look_angle_deg=None``: the camera points at the target, theta = atan(GR / h).
    A number: a fixed gimbal, theta is that angle everywhere.
    """
    h = chk.distances("altitude_m", altitude_m)
    g = chk.distances("ground_range_m", ground_range_m, zero_ok=True)
    r = np.hypot(h, g)
    if look_angle_deg is None:
        theta = np.arctan2(g, h)
    else:
        theta = np.full(np.broadcast(h, g).shape, math.radians(chk.look_angle_deg("look_angle_deg", look_angle_deg)))
    return Geometry(h, g, r, theta)


@dataclass(frozen=True)
class Gsd:
    """Ground sampling distance in metres per pixel (arrays shaped like the broadcast inputs)."""

    h_m: np.ndarray
    v_m: np.ndarray
    avg_m: np.ndarray
    geometry: Geometry


def gsd(camera: Camera, altitude_m: object, ground_range_m: object = 0.0,
        look_angle_deg: float | None = None) -> Gsd:
    """Eqs 4.3, 4.4 and 4.6 at the given positions."""
    geo = geometry(altitude_m, ground_range_m, look_angle_deg)
    h = camera.gsd_h_per_m * geo.slant_range_m
    v = camera.gsd_v_per_m * geo.slant_range_m / np.cos(geo.look_angle_rad)
    avg = np.sqrt(h * v)
    for what, value in (("GSD_H", h), ("GSD_V", v), ("GSD_avg", avg)):
        chk.finite_result(what, value, positive=True)
    return Gsd(h, v, avg, geo)


def gsd_avg_grid(camera: Camera, altitude_m: np.ndarray, ground_range_m: np.ndarray,
                 look_angle_deg: float | None = None) -> np.ndarray:
    """GSD_avg over the grid altitude (rows) x ground range (columns), the envelope's hot path.

    Equal to ``gsd(...).avg_m`` on ``altitude_m[:, None], ground_range_m[None, :]`` with the
    product folded into one constant: GSD_avg = sqrt(kH kV / cos theta) R.
    """
    h = altitude_m[:, None]
    g = ground_range_m[None, :]
    r = np.hypot(h, g)
    k2 = camera.gsd_h_per_m * camera.gsd_v_per_m
    if look_angle_deg is None:
        return np.sqrt(k2 * r / h) * r  # cos theta = h / R
    return math.sqrt(k2 / math.cos(math.radians(look_angle_deg))) * r


@dataclass(frozen=True)
class Footprint:
    """The ground area one frame covers, the camera tilted forward by ``tilt_deg`` from nadir.

    Distances run along the ground in the direction of the tilt, from the point below the
    aircraft (negative: behind it). ``far_m`` and the far width are +inf, and the area is
    +inf, when the top edge of the frame looks at or above the horizon.
    ``corners_m`` are (across, along) ground coordinates of the frame corners in the order
    near-left, near-right, far-right, far-left.
    """

    altitude_m: float
    tilt_deg: float
    near_m: float
    far_m: float
    near_width_m: float
    far_width_m: float

    @property
    def length_m(self) -> float:
        return self.far_m - self.near_m

    @property
    def area_m2(self) -> float:
        return 0.5 * (self.near_width_m + self.far_width_m) * self.length_m

    @property
    def bounded(self) -> bool:
        return math.isfinite(self.far_m)

    @property
    def corners_m(self) -> tuple[tuple[float, float], ...]:
        n, f = self.near_width_m / 2.0, self.far_width_m / 2.0
        return ((-n, self.near_m), (n, self.near_m), (f, self.far_m), (-f, self.far_m))


def footprint(camera: Camera, altitude_m: float, tilt_deg: float = 0.0) -> Footprint:
    """Footprint of a pinhole frame over flat ground: a rectangle at nadir, a trapezoid when tilted.

    With half-angles a = HFOV/2, b = VFOV/2 and tilt t, the frame edges meet the ground at
    h tan(t - b) (near) and h tan(t + b) (far), with widths 2 h tan(a) cos(b) / cos(t -/+ b).
    """
    return _footprint(camera, chk.distance("altitude_m", altitude_m), tilt_deg)


def _footprint(camera: Camera, altitude_m: float, tilt_deg: float) -> Footprint:
    """:func:`footprint` for any altitude > 0 (the envelope's largest altitude may lie beyond MAX_DISTANCE_M)."""
    h = chk.positive("altitude_m", altitude_m)
    t = math.radians(chk.look_angle_deg("tilt_deg", tilt_deg))
    a = math.radians(camera.hfov_deg) / 2.0
    b = math.radians(camera.vfov_deg) / 2.0
    near = h * math.tan(t - b)
    near_w = 2.0 * h * math.tan(a) * math.cos(b) / math.cos(t - b)
    if t + b >= math.pi / 2.0:
        far = far_w = math.inf
    else:
        far = h * math.tan(t + b)
        far_w = 2.0 * h * math.tan(a) * math.cos(b) / math.cos(t + b)
        chk.finite_result("footprint far edge", [far, far_w])
    chk.finite_result("footprint near edge", [near, near_w])
    return Footprint(h, math.degrees(t), near, far, near_w, far_w)


@dataclass(frozen=True)
class TargetSize:
    """Size of an object on the ground from its bounding box in the image (thesis 4.4.4)."""

    width_m: float
    height_m: float
    gsd_h_m: float
    gsd_v_m: float

    @property
    def critical_dimension_m(self) -> float:
        return math.sqrt(self.width_m * self.height_m)


def target_size(camera: Camera, bbox_width_px: float, bbox_height_px: float, altitude_m: float,
                ground_range_m: float = 0.0, look_angle_deg: float | None = None) -> TargetSize:
    """Size along an axis = pixels along that axis x the GSD along it."""
    w = chk.positive("bbox_width_px", bbox_width_px)
    hpx = chk.positive("bbox_height_px", bbox_height_px)
    if w > camera.width_px or hpx > camera.height_px:
        raise SensorQualityError(
            f"bounding box {w:g} x {hpx:g} px is larger than the image ({camera.width_px} x {camera.height_px} px)")
    g = gsd(camera, altitude_m, ground_range_m, look_angle_deg)
    gh, gv = float(g.h_m), float(g.v_m)
    size = TargetSize(w * gh, hpx * gv, gh, gv)
    chk.finite_result("target size", [size.width_m, size.height_m, size.critical_dimension_m], positive=True)
    return size
