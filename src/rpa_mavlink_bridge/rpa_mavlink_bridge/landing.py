"""LANDING_TARGET for ArduPilot precision landing (``PLND_TYPE = 1``, MAVLink), free of ROS and of I/O.

Input: the target in the camera optical frame (``vps/target/pose``: ``p_cam = R @ p_target + t``,
optical frame x right, y down, z forward) and its stamp. The aim point is ``aim_m`` in the
target frame, by default (``None``) the pad's centre: the origin of the board frame, which
vps_node latches on /tf_static as board -> target (:meth:`LandingTargetSender.set_centre`; for a
chessboard of ``c x r`` inner corners of ``s`` metres, whose target frame starts at the first
inner corner, ``((c - 1) s / 2, (r - 1) s / 2, 0)``; for the ChArUco pad its centre likewise).
Until that centre is known, a target pose is dropped as ``no_aim``.

What goes out, following MAVLink common's LANDING_TARGET:

- ``angle_x = atan2(x_c, z_c)``, ``angle_y = atan2(y_c, z_c)``: the aim point's angular offset
  from the image centre along the image x (right) and y (down) axes; ``distance = |p_cam|``;
  ``size_x, size_y``: the angle the pad (``size_m``) subtends at that distance;
- the position form: ``x, y, z`` = the aim point relative to the camera, in the vehicle's body
  FRD axes (the camera's mounting rotation ``camera_rpy_deg``, the optical frame in base_link
  FLU as vps_node's parameter of the same name, applied here), ``q`` = the target frame's
  orientation in body FRD (w, x, y, z), ``position_valid = 1``, ``frame = MAV_FRAME_BODY_FRD``.

What ArduPilot reads (AC_PrecLand_Companion::handle_msg, Copter 4.x): ``frame`` must be
MAV_FRAME_BODY_FRD (or LOCAL_FRD), else the message is refused ("Plnd: Frame not supported");
with ``position_valid = 1`` it takes the line of sight as ``(x, y, z) / distance`` (so ``distance``
must be ``|(x, y, z)|``, as here), otherwise ``(-tan(angle_y), tan(angle_x), 1)`` normalised,
which is the image axes of a downward camera whose image top points forward. Either vector is
then rotated by ``PLND_YAW_ALIGN`` and, unless ``PLND_ORIENT = 25`` (down), by ``PLND_ORIENT``,
and shifted by ``PLND_CAM_POS_*``; ``time_usec`` is not used: the measurement is timed at
arrival, less ``PLND_LAG``. Because the position form is already in body axes, the bridge wants
``PLND_ORIENT = 25`` and ``PLND_YAW_ALIGN = 0`` whatever the camera's mounting (the README has the
worked example); the camera's offset from the centre of gravity belongs in ``PLND_CAM_POS_*``
and is therefore *not* added to ``x, y, z``.

Staleness, its own rule: a pose older than ``max_age_s`` (stamp vs the node clock) is dropped,
never sent (ArduPilot would time it at arrival, so an old pose is a wrong one), as is one from the
future, one not newer than the last sent, and one behind the camera. Every drop is counted.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
from rpa_common.rotations import (
    CAMERA_DOWN_RPY_DEG,
    R_FLU_FRD,
    matrix_from_euler_zyx,
    matrix_from_quaternion,
    quat_wxyz_from_xyzw,
    quaternion_from_matrix,
)

MAV_FRAME_BODY_FRD = 12
LANDING_TARGET_TYPE_VISION_FIDUCIAL = 2


@dataclass(frozen=True)
class LandingTargetConfig:
    target_num: int = 0
    max_age_s: float = 0.2
    aim_m: tuple[float, float, float] | None = None  # the aim point in the target frame; None: the centre
    size_m: tuple[float, float] = (0.0, 0.0)  # the pad's width (image x) and height; 0: size not sent
    camera_rpy_deg: tuple[float, float, float] = CAMERA_DOWN_RPY_DEG
    position_form: bool = True

    def __post_init__(self) -> None:
        if not self.max_age_s > 0:
            raise ValueError("landing_target_max_age_s must be positive")
        if not 0 <= self.target_num <= 255:
            raise ValueError("landing_target_id must be 0..255")


@dataclass(frozen=True)
class LandingTarget:
    """The fields of one LANDING_TARGET."""

    time_usec: int
    target_num: int
    angle_x: float
    angle_y: float
    distance: float
    size_x: float
    size_y: float
    x: float
    y: float
    z: float
    q_wxyz: tuple[float, float, float, float]
    position_valid: int
    frame: int = MAV_FRAME_BODY_FRD
    type: int = LANDING_TARGET_TYPE_VISION_FIDUCIAL


def camera_in_frd(camera_rpy_deg: tuple[float, float, float]) -> np.ndarray:
    """``R_cam_in_frd``: the optical frame in the body FRD axes, from its orientation in base_link FLU."""
    r, p, y = (math.radians(float(a)) for a in camera_rpy_deg)
    return R_FLU_FRD @ matrix_from_euler_zyx(r, p, y)


def landing_target(stamp_ns: int, position: tuple[float, float, float], orientation_xyzw: tuple[float, ...],
                   config: LandingTargetConfig, R_cam_in_frd: np.ndarray | None = None,
                   aim_m: tuple[float, float, float] | np.ndarray | None = None) -> LandingTarget:
    """LANDING_TARGET of the target pose in the camera frame (``T_target_in_cam``), aimed at ``aim_m`` (default
    ``config.aim_m``, else the target frame's origin). ValueError when the aim point is not in front of the
    camera."""
    R = matrix_from_quaternion(orientation_xyzw)
    aim = aim_m if aim_m is not None else (config.aim_m if config.aim_m is not None else (0.0, 0.0, 0.0))
    p = R @ np.asarray(aim, dtype=float) + np.asarray(position, dtype=float)
    if not p[2] > 0:
        raise ValueError(f"the aim point is not in front of the camera (z {p[2]:.3g} m)")
    d = float(np.linalg.norm(p))
    R_cf = camera_in_frd(config.camera_rpy_deg) if R_cam_in_frd is None else R_cam_in_frd
    p_frd = R_cf @ p
    q = quat_wxyz_from_xyzw(quaternion_from_matrix(R_cf @ R))
    w, h = config.size_m
    return LandingTarget(
        time_usec=stamp_ns // 1000, target_num=config.target_num,
        angle_x=math.atan2(p[0], p[2]), angle_y=math.atan2(p[1], p[2]), distance=d,
        size_x=2.0 * math.atan2(w / 2.0, d) if w > 0 else 0.0, size_y=2.0 * math.atan2(h / 2.0, d) if h > 0 else 0.0,
        x=float(p_frd[0]), y=float(p_frd[1]), z=float(p_frd[2]),
        q_wxyz=tuple(float(c) for c in q) if config.position_form else (1.0, 0.0, 0.0, 0.0),
        position_valid=1 if config.position_form else 0)


@dataclass
class LandingTargetSender:
    """Target pose in, LANDING_TARGET (or a counted drop) out."""

    config: LandingTargetConfig = field(default_factory=LandingTargetConfig)
    counters: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def __post_init__(self) -> None:
        self._R_cf = camera_in_frd(self.config.camera_rpy_deg)
        self._last_ns = -1
        self.aim_m: np.ndarray | None = None if self.config.aim_m is None else np.asarray(self.config.aim_m, float)
        """The aim point in the target frame in use; None until the centre is known."""

    def set_centre(self, R_target_in_board: np.ndarray, t_target_in_board: np.ndarray) -> bool:
        """Learn the pad's centre (the board frame's origin) from ``T_target_in_board`` (``p_board = R p_target
        + t``), unless ``config.aim_m`` fixes the aim; True when the aim changed."""
        if self.config.aim_m is not None:
            return False
        R, t = np.asarray(R_target_in_board, float), np.asarray(t_target_in_board, float).reshape(3)
        if not (np.isfinite(R).all() and np.isfinite(t).all()):
            return False
        aim = -R.T @ t
        changed = self.aim_m is None or not np.allclose(aim, self.aim_m)
        self.aim_m = aim
        return changed

    def clock_stepped_back(self) -> None:
        """The ROS clock went back: the last sent stamp is no reference for the new ones."""
        self._last_ns = -1

    def process(self, stamp_ns: int, position: tuple[float, float, float], orientation_xyzw: tuple[float, ...],
                now_ros_ns: int, link_ready: bool = True) -> tuple[LandingTarget | None, str]:
        """``(message, "")`` or ``(None, drop reason)``; the reason is counted as ``landing_target_<reason>``."""
        self.counters["landing_target_received"] += 1
        if not all(math.isfinite(v) for v in (*position, *orientation_xyzw)) or \
                abs(sum(c * c for c in orientation_xyzw) - 1.0) > 0.02:
            return self._drop("bad_pose")
        age_s = (now_ros_ns - stamp_ns) / 1e9
        if stamp_ns <= 0:
            return self._drop("no_stamp")
        if age_s > self.config.max_age_s:
            return self._drop("stale")
        if age_s < -self.config.max_age_s:
            return self._drop("future_stamp")
        if stamp_ns <= self._last_ns:
            return self._drop("out_of_order")
        if not link_ready:
            return self._drop("link_down")
        if self.aim_m is None:
            return self._drop("no_aim")
        try:
            lt = landing_target(stamp_ns, position, orientation_xyzw, self.config, self._R_cf, self.aim_m)
        except ValueError:
            return self._drop("behind_camera")
        self._last_ns = stamp_ns
        self.counters["landing_target_sent"] += 1
        return lt, ""

    def _drop(self, reason: str) -> tuple[None, str]:
        self.counters[f"landing_target_dropped_{reason}"] += 1
        return None, reason
