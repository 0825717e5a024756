"""Rigid transforms: the :class:`Pose` type, pose interpolation and ``look_at`` (numpy only).

Naming: ``T_a_in_b`` is the pose of frame ``a`` expressed in frame ``b``; it maps points
from ``a`` to ``b``::

    p_b = T_a_in_b.apply(p_a) = T_a_in_b.R @ p_a + T_a_in_b.t
    T_a_in_c = T_b_in_c @ T_a_in_b          # composition
    T_b_in_a = T_a_in_b.inverse()

``cv2.solvePnP`` returns ``T_target_in_cam`` (``Pose.from_rvec_tvec(rvec, tvec)``).
Quaternions are ``(x, y, z, w)`` as in ``geometry_msgs/Quaternion``, normalised, ``w >= 0``.
The rotation math itself (quaternions, Euler angles, so(3)) lives in :mod:`rpa_common.rotations`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rpa_common.errors import GeometryError
from rpa_common.rotations import matrix_from_quaternion, quaternion_from_matrix, rotation_angle, slerp

_ORTHO_TOL = 1e-6


class Pose:
    """A rigid transform ``(R, t)``: rotation matrix (3, 3) and translation (3,), float64."""

    __slots__ = ("R", "t")

    def __init__(self, R: np.ndarray | Sequence | None = None, t: np.ndarray | Sequence | None = None) -> None:
        R = np.eye(3) if R is None else np.array(R, dtype=np.float64)
        t = np.zeros(3) if t is None else np.array(t, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or t.shape != (3,):
            raise GeometryError(f"a pose needs R of shape (3, 3) and t of 3 numbers, got {R.shape} and {t.shape}")
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise GeometryError("a pose holds NaN or inf")
        if np.abs(R.T @ R - np.eye(3)).max() > _ORTHO_TOL or np.linalg.det(R) < 0:
            raise GeometryError(f"R is not a rotation matrix: {R.tolist()}")
        self.R = R
        self.t = t

    @classmethod
    def _raw(cls, R: np.ndarray, t: np.ndarray) -> Pose:
        p = cls.__new__(cls)
        p.R, p.t = R, t
        return p

    # ---- construction -----------------------------------------------------------------------
    @classmethod
    def identity(cls) -> Pose:
        return cls._raw(np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, T: np.ndarray) -> Pose:
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4):
            raise GeometryError(f"a homogeneous transform is 4x4, got {T.shape}")
        return cls(T[:3, :3], T[:3, 3])

    @classmethod
    def from_rvec_tvec(cls, rvec: np.ndarray | Sequence, tvec: np.ndarray | Sequence) -> Pose:
        """From OpenCV's Rodrigues rotation vector and translation (e.g. ``cv2.solvePnP``)."""
        import cv2

        R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
        return cls(R, tvec)

    @classmethod
    def from_quaternion(cls, q_xyzw: np.ndarray | Sequence, t: np.ndarray | Sequence | None = None) -> Pose:
        return cls(matrix_from_quaternion(q_xyzw), t)

    # ---- conversion ----------------------------------------------------------------------------
    def as_matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    def to_quaternion(self) -> np.ndarray:
        """Rotation as a unit quaternion ``(x, y, z, w)`` with ``w >= 0``."""
        return quaternion_from_matrix(self.R)

    @property
    def rvec(self) -> np.ndarray:
        """Rodrigues rotation vector (3,)."""
        import cv2

        return cv2.Rodrigues(self.R)[0].reshape(3)

    # ---- algebra ----------------------------------------------------------------------------------
    def __matmul__(self, other: Pose) -> Pose:
        """``T_b_in_c @ T_a_in_b = T_a_in_c``."""
        if not isinstance(other, Pose):
            return NotImplemented
        return Pose._raw(self.R @ other.R, self.R @ other.t + self.t)

    def inverse(self) -> Pose:
        Rt = self.R.T
        return Pose._raw(Rt, -Rt @ self.t)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform (N, 3) (or (3,)) points."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.R.T + self.t

    def rotation_angle_to(self, other: Pose) -> float:
        """Angle (rad) of the rotation between this pose's and ``other``'s orientation."""
        return rotation_angle(self.R, other.R)

    def distance_to(self, other: Pose) -> float:
        """Distance (m) between the two translations."""
        return float(np.linalg.norm(self.t - other.t))

    def __repr__(self) -> str:
        q = self.to_quaternion()
        return f"Pose(t={np.round(self.t, 6).tolist()}, q_xyzw={np.round(q, 6).tolist()})"


# ---- interpolation and construction ------------------------------------------------------
def interpolate(p0: Pose, p1: Pose, s: float) -> Pose:
    """Pose between ``p0`` (s=0) and ``p1`` (s=1): linear in translation, slerp in rotation."""
    q = slerp(p0.to_quaternion(), p1.to_quaternion(), s)
    return Pose._raw(matrix_from_quaternion(q), (1.0 - s) * p0.t + s * p1.t)


def look_at(eye: np.ndarray | Sequence, target: np.ndarray | Sequence,
            up: np.ndarray | Sequence = (0.0, 0.0, 1.0)) -> Pose:
    """Pose of a camera OPTICAL frame (z forward, x right, y down) at ``eye`` looking at ``target``.

    All three are in the same (world) frame; ``up`` is the world direction that should appear
    upwards in the image (image y points against it). Returns ``T_cam_in_world``.
    """
    eye = np.asarray(eye, dtype=np.float64).reshape(3)
    z = np.asarray(target, dtype=np.float64).reshape(3) - eye
    nz = np.linalg.norm(z)
    if nz < 1e-12:
        raise GeometryError("look_at: eye and target coincide")
    z /= nz
    up = np.asarray(up, dtype=np.float64).reshape(3)
    x = np.cross(z, up)  # image x = y_img x z = (-up) x z = z x up
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise GeometryError("look_at: the up direction is parallel to the viewing direction")
    x /= nx
    y = np.cross(z, x)
    return Pose._raw(np.column_stack([x, y, z]), eye)
