"""Effects change the image as they should, are seeded and reproducible, and bad settings raise."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.errors import SimError
from rpa_sim.render import Effects, SimCamera, WaypointTrajectory, apply_effects, motion_kernel
from rpa_sim.render.trajectory import Waypoint

BOARD = ChessboardTarget(7, 5, 0.03, 0.02)
CAM = CameraModel.from_fov(240, 180, 60.0)
FRONT = Pose(t=-BOARD.center + np.array([0, 0, 0.45]))


@pytest.fixture(scope="module")
def clean() -> np.ndarray:
    return SimCamera(CAM, BOARD).frame_at_pose(FRONT).image


def with_effects(**kw) -> SimCamera:
    return SimCamera(CAM, BOARD, effects=Effects(**kw))


def grad_energy(img: np.ndarray) -> tuple[float, float]:
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float64)
    return float(np.abs(np.diff(g, axis=1)).sum()), float(np.abs(np.diff(g, axis=0)).sum())


def test_clean_image_is_grey_bgr8(clean):
    assert clean.shape == (180, 240, 3) and clean.dtype == np.uint8
    np.testing.assert_array_equal(clean[..., 0], clean[..., 1])
    np.testing.assert_array_equal(clean[..., 0], clean[..., 2])
    assert clean.min() == 25 and clean.max() == 225  # black_dn / white_dn


def test_noise_statistics_and_seeding(clean):
    sim = with_effects(noise_sigma_dn=4.0, seed=3)
    a = sim.frame_at_pose(FRONT, t=1.0).image
    d = a.astype(float) - clean
    assert abs(d.mean()) < 0.1
    assert d.std() == pytest.approx(4.0, rel=0.05)
    np.testing.assert_array_equal(a, with_effects(noise_sigma_dn=4.0, seed=3).frame_at_pose(FRONT, t=1.0).image)
    assert np.any(a != sim.frame_at_pose(FRONT, t=2.0).image)  # a new frame, new noise
    assert np.any(a != with_effects(noise_sigma_dn=4.0, seed=4).frame_at_pose(FRONT, t=1.0).image)


def test_gaussian_blur_smooths_and_keeps_the_mean(clean):
    b = with_effects(blur_sigma_px=1.5).frame_at_pose(FRONT).image
    assert b.astype(float).mean() == pytest.approx(clean.astype(float).mean(), abs=0.5)
    gx0, gy0 = grad_energy(clean)
    gx1, gy1 = grad_energy(b)
    # total variation is kept by a blur across a step, the peak gradient is not
    assert np.abs(np.diff(b[..., 0].astype(int), axis=1)).max() < 0.6 * np.abs(np.diff(clean[..., 0].astype(int),
                                                                                         axis=1)).max()
    assert gx1 == pytest.approx(gx0, rel=0.1) and gy1 == pytest.approx(gy0, rel=0.1)


def peak(img: np.ndarray, axis: int) -> int:
    """Largest step between neighbouring pixels along ``axis`` (1: along x, 0: along y)."""
    return int(np.abs(np.diff(img[..., 0].astype(int), axis=axis)).max())


def test_fixed_motion_blur_is_directional(clean):
    mx = with_effects(motion_blur_px=8.0, motion_blur_angle_deg=0.0).frame_at_pose(FRONT).image
    my = with_effects(motion_blur_px=8.0, motion_blur_angle_deg=90.0).frame_at_pose(FRONT).image
    assert peak(mx, 1) < 0.3 * peak(clean, 1) and peak(mx, 0) > 0.8 * peak(clean, 0)
    assert peak(my, 0) < 0.3 * peak(clean, 0) and peak(my, 1) > 0.8 * peak(clean, 1)


def test_motion_kernel_is_a_normalised_centred_segment():
    k = motion_kernel(6.0, 0.0)
    assert k.sum() == pytest.approx(1.0)
    ys, xs = np.nonzero(k > 1e-6)
    c = k.shape[0] // 2
    assert set(ys) == {c} and xs.min() == c - 3 and xs.max() == c + 3
    cy, cx = np.mgrid[0:k.shape[0], 0:k.shape[1]]
    assert (k * cx).sum() == pytest.approx(c) and (k * cy).sum() == pytest.approx(c)
    assert motion_kernel(0.1, 0.0) is None


def test_motion_blur_from_the_trajectory_kernel_and_exact_agree():
    # the camera slides along +x at 1 m/s 0.45 m in front: the board moves left in the image
    traj = WaypointTrajectory([Waypoint(0.0, BOARD.center + np.array([-0.5, 0, -0.45])),
                               Waypoint(1.0, BOARD.center + np.array([0.5, 0, -0.45]))])
    still = SimCamera(CAM, BOARD, traj).frame(0.5)
    kern = SimCamera(CAM, BOARD, traj, Effects(exposure_s=0.01)).frame(0.5)
    exact = SimCamera(CAM, BOARD, traj, Effects(exposure_s=0.01, motion_blur="exact", motion_samples=16)).frame(0.5)
    # 0.01 m of travel at 0.45 m: 4.6 px of blur along x (squares are 13.9 px), none along y
    for f in (kern, exact):
        np.testing.assert_allclose(f.corners_px, still.corners_px)  # ground truth at mid-exposure
        assert peak(f.image, 1) < 0.4 * peak(still.image, 1)
        assert peak(f.image, 0) > 0.9 * peak(still.image, 0)
    assert np.abs(kern.image.astype(int) - exact.image).mean() < 2.0


def test_gain_and_brightness(clean):
    g = with_effects(gain=0.5, brightness_dn=10).frame_at_pose(FRONT).image
    np.testing.assert_allclose(g.astype(float), np.rint(clean * 0.5 + 10), atol=1)
    sat = with_effects(gain=2.0).frame_at_pose(FRONT).image
    np.testing.assert_array_equal(sat, np.minimum(clean.astype(int) * 2, 255))
    assert np.any(sat == 255)


def test_jpeg_matches_opencv_round_trip(clean):
    j = with_effects(jpeg_quality=30).frame_at_pose(FRONT).image
    _, buf = cv2.imencode(".jpg", clean, [cv2.IMWRITE_JPEG_QUALITY, 30])
    np.testing.assert_array_equal(j, cv2.imdecode(buf, cv2.IMREAD_COLOR))
    assert np.any(j != clean)
    hi = with_effects(jpeg_quality=95).frame_at_pose(FRONT).image
    assert np.abs(hi.astype(int) - clean).mean() < np.abs(j.astype(int) - clean).mean()


def test_apply_effects_on_float_input():
    img = np.full((10, 12), 100.4, np.float32)
    out = apply_effects(img, Effects())
    assert out.shape == (10, 12, 3) and np.all(out == 100)


@pytest.mark.parametrize("kw", [dict(blur_sigma_px=-1), dict(noise_sigma_dn=float("nan")), dict(jpeg_quality=101),
                                dict(jpeg_quality=50.5), dict(gain=0), dict(exposure_s=-0.01),
                                dict(motion_blur="smear"), dict(motion_samples=1), dict(seed=-1),
                                dict(blur_sigma_px=True), dict(motion_blur_px=1000)])
def test_bad_effects_raise(kw):
    with pytest.raises(SimError):
        Effects(**kw)
