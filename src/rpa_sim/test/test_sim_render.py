"""The renderer against independent references: cv2.projectPoints for the ground truth, corners
detected in the rendered image (findChessboardCorners + cornerSubPix), solvePnP for the frame
convention, and a brute-force numpy ray caster for the image itself."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose, look_at

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.errors import SimError
from rpa_sim.render import Background, Renderer, SimCamera, hover
from rpa_sim.render.renderer import reproject, sample_offsets

BOARD = ChessboardTarget(9, 6, 0.04, 0.03)
W, H = 640, 480
SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


def poses_moderate() -> list[Pose]:
    """Fronto-parallel-ish hover (the hardest case for pixel locking) and oblique views, the board
    spanning 35-55 % of the width."""
    c = BOARD.center
    ps = [hover(BOARD, 0.7).pose(t).inverse() for t in np.linspace(0.0, 4.0, 5)]
    for eye in ([0.3, 0.1, -0.6], [-0.1, -0.35, -0.55], [0.45, 0.1, -0.45], [0.0, 0.0, -1.1]):
        ps.append(look_at(c + np.array(eye), c, up=(0, -1, 0)).inverse())
    return ps


@pytest.fixture(scope="module", params=[0.0, -0.25], ids=["no-distortion", "k1=-0.25"])
def sim(request):
    cam = CameraModel.from_fov(W, H, 60.0, D=(request.param, 0, 0, 0, 0))
    return SimCamera(cam, BOARD)  # default settings


def detect(image: np.ndarray, target: ChessboardTarget, gt: np.ndarray) -> np.ndarray:
    g = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    ok, c = cv2.findChessboardCorners(g, target.pattern_size)
    assert ok, "the board was not found in the rendered image"
    c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), SUBPIX).reshape(-1, 2)
    # OpenCV may list the corners from the other end (half-turn ambiguity of the pattern)
    if np.linalg.norm(c[0] - gt[0]) > np.linalg.norm(c[-1] - gt[0]):
        c = c[::-1]
    return c


def test_ground_truth_is_projectpoints(sim):
    for pose in poses_moderate():
        f = sim.frame_at_pose(pose)
        ref, _ = cv2.projectPoints(BOARD.object_points, pose.rvec, pose.t, sim.camera.K, sim.camera.D)
        np.testing.assert_allclose(f.corners_px, ref.reshape(-1, 2), atol=1e-9)
        assert f.in_view and f.all_corners_visible


def test_detected_corners_match_ground_truth(sim):
    errs = []
    for pose in poses_moderate():
        f = sim.frame_at_pose(pose)
        errs.append(np.linalg.norm(detect(f.image, BOARD, f.corners_px) - f.corners_px, axis=1))
    e = np.concatenate(errs)
    assert np.median(e) < 0.1, f"median {np.median(e):.3f} px"
    assert e.max() < 0.3, f"max {e.max():.3f} px"


def test_solvepnp_on_detected_corners_recovers_the_pose(sim):
    """The target frame is the one solvePnP returns for object_points (z into the board)."""
    pose = poses_moderate()[5]
    f = sim.frame_at_pose(pose)
    c = detect(f.image, BOARD, f.corners_px)
    ok, rvec, tvec = cv2.solvePnP(BOARD.object_points, c, sim.camera.K, sim.camera.D)
    assert ok
    est = Pose.from_rvec_tvec(rvec, tvec)
    assert est.distance_to(pose) < 2e-3 * np.linalg.norm(pose.t)
    assert np.degrees(est.rotation_angle_to(pose)) < 0.2
    assert pose.R[2, 2] > 0  # the board's z points away from the camera that sees its front


@pytest.mark.parametrize("ss", [1, 3])
def test_other_supersampling_factors_are_accurate(ss):
    cam = CameraModel.from_fov(480, 360, 60.0, D=(-0.25, 0, 0, 0, 0))
    board = ChessboardTarget(7, 5, 0.04, 0.03)
    sim = SimCamera(cam, board, supersampling=ss, texel_px=2.0 if ss == 1 else None)
    c = board.center
    errs = []
    for eye in ([0.0, 0.0, -0.6], [0.2, 0.05, -0.5], [-0.05, -0.25, -0.5]):
        f = sim.frame_at_pose(look_at(c + np.array(eye), c, up=(0, -1, 0)).inverse())
        errs.append(np.linalg.norm(detect(f.image, board, f.corners_px) - f.corners_px, axis=1))
    e = np.concatenate(errs)
    assert np.median(e) < 0.1 and e.max() < 0.3, (np.median(e), e.max())


def brute_force(cam: CameraModel, target: ChessboardTarget, pose: Pose, bg: float, n: int) -> np.ndarray:
    """Straight numpy ray casting with n x n point samples per pixel: reference image (float)."""
    off = (np.arange(n) + 0.5) / n - 0.5
    u = (np.arange(cam.width)[:, None] + off).reshape(-1)
    v = (np.arange(cam.height)[:, None] + off).reshape(-1)
    uu, vv = np.meshgrid(u, v)
    rays = cam.undistort_points(np.column_stack([uu.ravel(), vv.ravel()]))
    d = np.column_stack([rays, np.ones(len(rays))]) @ pose.R  # ray directions in the target frame
    o = pose.inverse().t  # camera centre in the target frame
    lam = -o[2] / d[:, 2]
    hit = o[:2] + lam[:, None] * d[:, :2]
    refl = target.reflectance(hit[:, 0], hit[:, 1])
    val = np.where(np.isnan(refl) | (lam <= 0), bg, 25 + 200 * np.nan_to_num(refl))
    return val.reshape(cam.height, n, cam.width, n).mean(axis=(1, 3))


def test_image_matches_brute_force_ray_casting():
    cam = CameraModel.from_fov(160, 120, 60.0, D=(-0.25, 0.05, 0, 0, 0))
    board = ChessboardTarget(5, 4, 0.05, 0.03)
    pose = look_at(board.center + np.array([0.15, -0.1, -0.45]), board.center, up=(0, -1, 0)).inverse()
    r = Renderer(cam, board, supersampling=3, background=Background("grey", level_dn=110))
    img = r.render(pose).astype(np.float64)
    ref = brute_force(cam, board, pose, 110.0, 8)
    assert np.abs(img - ref).mean() < 1.5
    # edges agree to well under a pixel: compare after a blur that hides the filter difference
    a, b = cv2.GaussianBlur(img, (0, 0), 1.0), cv2.GaussianBlur(ref, (0, 0), 1.0)
    assert np.abs(a - b).max() < 12  # a 0.5 px shift of a 200 DN edge would give ~40
    shifted = brute_force(cam, board, Pose(pose.R, pose.t + np.array([0.003, 0, 0])), 110.0, 8)
    assert np.abs(a - cv2.GaussianBlur(shifted, (0, 0), 1.0)).max() > 25  # the check can fail


def test_sample_offsets_rotated_grid():
    for s in (1, 2, 3, 4):
        ox, oy = sample_offsets(s)
        assert len(np.unique(ox)) == s * s and len(np.unique(oy)) == s * s
        assert np.all(np.abs(ox) < 0.5) and np.all(np.abs(oy) < 0.5)
        assert abs(ox.mean()) < 1e-12 and abs(oy.mean()) < 1e-12
    ox, oy = sample_offsets(2)
    np.testing.assert_allclose(sorted(zip(ox.ravel(), oy.ravel(), strict=True)),
                               sorted([(-0.375, -0.125), (0.125, -0.375), (-0.125, 0.375), (0.375, 0.125)]))


def test_board_out_of_view_behind_and_edge_on_give_background():
    cam = CameraModel.from_fov(160, 120, 60.0)
    r = Renderer(cam, BOARD, supersampling=2, background=Background("grey", level_dn=90))
    away = Pose(t=[5.0, 0.0, 1.0])  # far off to the side
    behind = Pose(t=[-0.1, -0.1, -1.0])
    edge_on = Pose(cv2.Rodrigues(np.array([np.pi / 2, 0, 0]))[0], [0.0, 0.0, 0.0])
    for p in (away, behind, edge_on):
        np.testing.assert_array_equal(r.render(p), 90)


def test_board_crossing_the_camera_plane_renders_only_the_front_part():
    cam = CameraModel.from_fov(160, 120, 90.0)
    board = ChessboardTarget(9, 6, 0.04, 0.03)
    r = Renderer(cam, board, supersampling=1, background=Background("grey", level_dn=90))
    # the board's plane tilted 80 deg about x, passing just in front of the camera: half of it behind
    R = cv2.Rodrigues(np.array([np.radians(80), 0, 0]))[0]
    pose = Pose(R, -R @ board.center + np.array([0, 0, 0.01]))
    img = r.render(pose)
    ref = brute_force(cam, board, pose, 90.0, 1)
    assert np.mean(img.astype(float) != np.rint(ref)) < 0.02  # the same pixels, but on edges


def test_folding_lens_corners_are_black_and_corners_outside_are_not_visible():
    # k1 = -0.25 alone folds back at r ~ 1.15: a 100 deg lens's corners lie past the fold
    cam = CameraModel.from_fov(200, 150, 100.0, D=(-0.25, 0, 0, 0, 0))
    r = Renderer(cam, BOARD, supersampling=1, background=Background("grey", level_dn=90))
    # valid where the distorted radius is below the fold's r_d = sqrt(4/3) * (1 - 1/3)
    u, v = np.meshgrid(np.arange(200) - cam.cx, np.arange(150) - cam.cy)
    expected = np.mean(np.hypot(u, v) / cam.fx < np.sqrt(4 / 3) * (2 / 3))
    assert abs(r.valid_fraction - expected) < 0.03, (r.valid_fraction, expected)
    img = r.render(Pose(t=[5.0, 0, 1]))
    assert img[0, 0] == 0 and img[75, 100] == 90
    sim = SimCamera(cam, BOARD, supersampling=1)
    # a point far outside the field whose projection folds back into the image
    p = Pose.identity()
    far = np.array([[2.215, 0.0, 1.0]])  # r = 2.215: r (1 - r**2 / 4) = -0.5, inside the image
    px, vis = sim.project(p, far)
    inside = 0 <= px[0, 0] < cam.width and 0 <= px[0, 1] < cam.height
    assert inside and not vis[0]


def test_partially_visible_board_is_not_in_view():
    cam = CameraModel.from_fov(320, 240, 60.0)
    sim = SimCamera(cam, BOARD, supersampling=1)
    pose = Pose(t=-BOARD.center + np.array([0.3, 0.0, 0.6]))  # board partly out on the right
    f = sim.frame_at_pose(pose)
    assert not f.in_view
    assert 0 < f.corners_visible.sum() < BOARD.n_corners
    u = f.corners_px[:, 0]
    np.testing.assert_array_equal(f.corners_visible, (u >= -0.5) & (u <= 319.5))


@pytest.mark.parametrize("kw", [dict(supersampling=0), dict(supersampling=2.5), dict(supersampling=9),
                                dict(black_dn=-1), dict(white_dn=300), dict(texel_px=0.0),
                                dict(background="grey")])
def test_bad_renderer_config_raises(kw):
    cam = CameraModel.from_fov(64, 48, 60.0)
    with pytest.raises(SimError):
        Renderer(cam, BOARD, **kw)


@pytest.mark.parametrize("kw", [dict(kind="checker"), dict(level_dn=300), dict(amplitude_dn=-1),
                                dict(scale_px=0.5)])
def test_bad_background_raises(kw):
    with pytest.raises(SimError):
        Background(**kw)


def test_backgrounds():
    grey = Background("grey", level_dn=77).image(40, 30)
    assert grey.shape == (30, 40) and np.all(grey == 77)
    grad = Background("gradient", level_dn=100, amplitude_dn=40).image(40, 30).astype(int)
    assert grad[0, 0] == 60 and grad[-1, -1] == 140 and np.all(np.diff(grad, axis=1) >= 0)
    n1 = Background("noise", seed=1).image(64, 48)
    assert n1.std() > 5
    np.testing.assert_array_equal(n1, Background("noise", seed=1).image(64, 48))
    assert np.any(n1 != Background("noise", seed=2).image(64, 48))


def test_renderer_rejects_non_pose():
    r = Renderer(CameraModel.from_fov(64, 48, 60.0), BOARD, supersampling=1)
    with pytest.raises(SimError):
        r.render(np.eye(4))


@pytest.mark.parametrize("D, model", [((-0.25, 0.05, 0.001, -0.002, 0.01), "plumb_bob"),
                                      ((-0.25, 0.05, 0.001, -0.002), "plumb_bob"),
                                      ((-0.25, 0.05, 0.001, -0.002, 0.01, 0.1, 0.01, 0.002), "rational_polynomial"),
                                      ((0.1, 0.01, 0.0, 0.0), "equidistant")])
def test_reproject_matches_camera_project(D, model):
    cam = CameraModel(640, 480, [[500, 0.5, 320], [0, 510, 240], [0, 0, 1]], D, model)
    xy = np.random.default_rng(1).uniform(-0.8, 0.8, (500, 2))
    ref = cam.project(np.column_stack([xy, np.ones(len(xy))]))
    np.testing.assert_allclose(reproject(cam, xy), ref, atol=1e-9)
