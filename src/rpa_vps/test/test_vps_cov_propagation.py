"""The vehicle covariance (FrameChain.vehicle_with_cov) against Monte Carlo through the exact chain:
the unscented transform keeps the second-order (range) term of a large tilt error that the
Jacobian drops, and a two-mode mixture is the moment of both modes each mapped exactly."""

from __future__ import annotations

import math

import numpy as np
from rpa_common.geometry import Pose
from rpa_common.rotations import so3_exp

from rpa_camera.target import ChessboardTarget
from rpa_vps.vps import FrameChain, pose_error, pose_from_xyz_rpy_deg
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG, perturb, propagation_jacobian, unscented_covariance

BOARD = ChessboardTarget(7, 5, 0.028)
CHAIN = FrameChain(BOARD, pose_from_xyz_rpy_deg((0.05, 0.0, -0.02), CAMERA_DOWN_RPY_DEG))
T = Pose(so3_exp([0.02, -0.03, 0.3]), np.array([0.0, 0.0, 4.0]) - so3_exp([0.02, -0.03, 0.3]) @ BOARD.center)
# far face-on: tilt weakly observed (3 deg), range and bearing well (2 mm)
CORE = np.diag([0.002 ** 2, 0.002 ** 2, 0.002 ** 2, math.radians(3.0) ** 2, math.radians(3.0) ** 2, 1e-6])


def monte_carlo(components: list[tuple[float, Pose]], n: int = 40000, seed: int = 1) -> np.ndarray:
    """Second moment about CHAIN.vehicle(T) of the mixture of N(mode, CORE) mapped exactly."""
    rng = np.random.default_rng(seed)
    out, L = CHAIN.vehicle(T), np.linalg.cholesky(CORE)
    acc = np.zeros((6, 6))
    weights = np.array([w for w, _ in components])
    picks = rng.choice(len(components), size=n, p=weights / weights.sum())
    for k in picks:
        v = CHAIN.vehicle(perturb(components[k][1], L @ rng.normal(size=6)))
        d = pose_error(v.R, v.t, out.R, out.t)
        acc += np.outer(d, d)
    return acc / n


def spread(cov: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Eigenvalues of cov^-1 ref: how much larger the true spread is than ``cov`` says, per direction
    (all 1 = the same matrix; NEES/6 of errors drawn from ``ref`` is their mean)."""
    L = np.linalg.cholesky(cov)
    return np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, ref).T))


def test_unscented_keeps_the_range_term_the_jacobian_drops():
    _, cov = CHAIN.vehicle_with_cov(T, CORE)
    ref = monte_carlo([(1.0, T)])
    J = propagation_jacobian(CHAIN.vehicle, T)
    lin = J @ CORE @ J.T
    e, e_lin = spread(cov, ref), spread(lin, ref)
    assert e.min() > 0.8 and e.max() < 1.5, e
    assert e_lin.max() > 20, e_lin  # the Jacobian's thin direction: the range, r d^2 / 2 of the tilt
    # vehicle z is the range here (camera looking down); the unscented term misses the cross term
    # of the two tilts (1/4 of it when they are equally uncertain), the Jacobian all of it
    assert 0.7 < cov[2, 2] / ref[2, 2] < 1.1, (cov[2, 2], ref[2, 2])
    assert lin[2, 2] < 0.1 * ref[2, 2], (lin[2, 2], ref[2, 2])


def test_two_mode_mixture_is_the_moment_of_both_modes_mapped_exactly():
    other = Pose(so3_exp([math.radians(12.0), 0.0, 0.0]) @ T.R, T.t + np.array([0.0, 0.01, 0.0]))
    w = 0.3
    _, cov = CHAIN.vehicle_with_cov(T, CORE, (w, (other.R, other.t), (T.R, T.t)))
    ref = monte_carlo([(1 - w, T), (w, other)])
    e = spread(cov, ref)
    assert e.min() > 0.6 and e.max() < 1.5, e
    # the old way: the target-space mixture through the Jacobian at the chosen mode
    d = pose_error(other.R, other.t, T.R, T.t)
    J = propagation_jacobian(CHAIN.vehicle, T)
    lin = J @ (CORE + w * np.outer(d, d)) @ J.T
    assert spread(lin, ref).max() > 5.0, spread(lin, ref)  # over-confident in some direction


def test_the_vectorised_chain_gives_the_generic_loops_covariance():
    other = Pose(so3_exp([math.radians(12.0), 0.0, 0.0]) @ T.R, T.t + np.array([0.0, 0.01, 0.0]))
    out = CHAIN.vehicle(T)
    np.testing.assert_allclose(CHAIN.vehicle_with_cov(T, CORE)[1], unscented_covariance(CHAIN.vehicle, T, CORE),
                               rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(unscented_covariance(CHAIN.vehicle, other, CORE, about=out, errors=CHAIN.errors_many),
                               unscented_covariance(CHAIN.vehicle, other, CORE, about=out), rtol=1e-9, atol=1e-15)
