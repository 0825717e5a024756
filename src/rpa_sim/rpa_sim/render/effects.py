"""Image effects of the synthetic camera, applied in the order a real camera forms them.

1. motion blur: a linear kernel (``motion_blur_px`` at ``motion_blur_angle_deg``, or derived
   from the camera motion over ``exposure_s``; see :class:`rpa_sim.render.SimCamera`);
2. optical blur: Gaussian of ``blur_sigma_px``;
3. exposure: ``gain`` x image + ``brightness_dn`` (saturates at 0 and 255);
4. sensor noise: Gaussian of ``noise_sigma_dn``, reproducible from ``seed`` and the frame key;
5. quantisation to uint8, grey -> bgr8;
6. JPEG compression at ``jpeg_quality`` (0: off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import cv2
import numpy as np

from rpa_sim.errors import SimError

MOTION_BLUR_MODES = ("kernel", "exact")


@dataclass(frozen=True)
class Effects:
    """Effect settings; the defaults are a clean image (no effect at all).

    ``exposure_s`` > 0 blurs with the camera motion over the exposure, centred on the frame time:
    ``motion_blur="kernel"`` (cheap: one linear kernel from the mean image motion of the board's
    corners) or ``"exact"`` (the mean of ``motion_samples`` renders spread over the exposure, which
    costs that many renders). ``motion_blur_px`` / ``motion_blur_angle_deg`` give a fixed linear
    blur instead (angle 0 = along +x of the image, 90 = along +y); the two add up.
    """

    blur_sigma_px: float = 0.0
    noise_sigma_dn: float = 0.0
    jpeg_quality: int = 0
    gain: float = 1.0
    brightness_dn: float = 0.0
    exposure_s: float = 0.0
    motion_blur: str = "kernel"
    motion_samples: int = 8
    motion_blur_px: float = 0.0
    motion_blur_angle_deg: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "motion_blur":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise SimError(f"effect {f.name} must be a finite number, got {v!r}")
        for name in ("blur_sigma_px", "noise_sigma_dn", "exposure_s", "motion_blur_px"):
            if getattr(self, name) < 0:
                raise SimError(f"effect {name} must be >= 0, got {getattr(self, name)}")
        if self.blur_sigma_px > 50 or self.motion_blur_px > 200:
            raise SimError("effect blur_sigma_px must be <= 50 and motion_blur_px <= 200")
        if self.gain <= 0:
            raise SimError(f"effect gain must be > 0, got {self.gain}")
        if int(self.jpeg_quality) != self.jpeg_quality or not 0 <= self.jpeg_quality <= 100:
            raise SimError(f"effect jpeg_quality must be an integer in 0..100 (0: off), got {self.jpeg_quality}")
        if self.motion_blur not in MOTION_BLUR_MODES:
            raise SimError(f"unknown motion_blur '{self.motion_blur}' (known: {', '.join(MOTION_BLUR_MODES)})")
        if int(self.motion_samples) != self.motion_samples or not 2 <= self.motion_samples <= 64:
            raise SimError(f"effect motion_samples must be an integer in 2..64, got {self.motion_samples}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise SimError(f"effect seed must be an integer >= 0, got {self.seed}")


def motion_kernel(dx_px: float, dy_px: float) -> np.ndarray | None:
    """Normalised float32 kernel of a uniform linear motion over ``(dx, dy)`` pixels, centred."""
    length = math.hypot(dx_px, dy_px)
    if length < 0.25:
        return None
    half = math.ceil(max(abs(dx_px), abs(dy_px)) / 2.0) + 1
    k = np.zeros((2 * half + 1, 2 * half + 1), np.float32)
    n = max(16, math.ceil(length * 8))
    s = (np.arange(n) + 0.5) / n - 0.5
    x = half + s * dx_px
    y = half + s * dy_px
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    for ddx, ddy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(k, (y0 + ddy, x0 + ddx), w.astype(np.float32))
    return k / k.sum()


def frame_seed(seed: int, key: int) -> int:
    """A 31-bit seed for one frame from the effect seed and a frame key (e.g. time in us)."""
    return int(np.random.SeedSequence([int(seed), int(key) & 0xFFFFFFFFFFFFFFFF]).generate_state(1)[0]) & 0x7FFFFFFF


def apply_effects(grey: np.ndarray, effects: Effects, key: int = 0,
                  motion_px: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Apply ``effects`` to a grey image (uint8 or float32 DN); returns (H, W, 3) bgr8.

    ``motion_px`` is the image motion over the exposure from the scene (added to the fixed blur);
    ``key`` selects the noise of this frame (same key, same noise).
    """
    e = effects
    a = math.radians(e.motion_blur_angle_deg)
    dx = motion_px[0] + e.motion_blur_px * math.cos(a)
    dy = motion_px[1] + e.motion_blur_px * math.sin(a)
    kernel = motion_kernel(dx, dy)
    needs_float = (kernel is not None or e.blur_sigma_px > 0 or e.gain != 1.0 or e.brightness_dn != 0
                   or e.noise_sigma_dn > 0 or grey.dtype != np.uint8)
    if needs_float:
        img = grey.astype(np.float32, copy=grey.dtype != np.float32)
        if kernel is not None:
            img = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REPLICATE)
        if e.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), e.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        if e.gain != 1.0 or e.brightness_dn != 0:
            img = img * np.float32(e.gain) + np.float32(e.brightness_dn)
        if e.noise_sigma_dn > 0:
            noise = np.empty(img.shape, np.float32)
            cv2.setRNGSeed(frame_seed(e.seed, key))  # OpenCV's RNG is thread-local
            cv2.randn(noise, 0.0, float(e.noise_sigma_dn))
            cv2.add(img, noise, dst=img)
        out = cv2.convertScaleAbs(np.maximum(img, 0.0, out=img))  # rounds, saturates at 255
    else:
        out = grey
    bgr = cv2.cvtColor(out, cv2.COLOR_GRAY2BGR)
    if e.jpeg_quality > 0:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(e.jpeg_quality)])
        if not ok:  # pragma: no cover - OpenCV built without JPEG
            raise SimError("this OpenCV cannot encode JPEG")
        bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return bgr
