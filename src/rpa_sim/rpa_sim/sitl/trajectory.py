"""The sim camera's trajectory in a closed loop: the camera where SITL's vehicle truly is (sim only).

:class:`SitlTrajectory` is a trajectory for :class:`rpa_sim`'s sim camera (``pose(t)``: the
camera optical frame in the target frame at scene time ``t``). It reads the vehicle's true
state from SITL (:class:`rpa_sim.sitl.mav.TruthLink`, ``SIM_STATE`` on its own SITL port) and
puts the camera on it through the same frame chain vps_node inverts
(:class:`rpa_vps.vps.frames.FrameChain`): the pad lies face up with its axes east/north (``map``
is ENU at the pad's centre, ``board_xyz_m`` below the vehicle's resting point), the camera is
mounted on base_link at ``camera_xyz_m`` / ``camera_rpy_deg`` (vps_node's own defaults: looking
down). Scene time is mapped to wall time by :meth:`bind_clock` (the sim source calls it with the
wall time of scene time 0), and the truth is predicted to each frame's instant.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from rpa_common.errors import UserError
from rpa_common.geometry import Pose
from rpa_common.rotations import CAMERA_DOWN_RPY_DEG, ned_to_enu, orientation_ned_to_enu

from rpa_camera.target import Target
from rpa_sim.sitl.mav import TruthLink
from rpa_vps.vps.frames import FrameChain, pose_from_xyz_rpy_deg

FIRST_STATE_TIMEOUT_S = 30.0


class SitlTrajectory:
    """See the module doc. ``url``: SITL's port for the camera's truth; ``pad_origin``: the pad
    centre's (lat, lon, alt AMSL) as SITL's vehicle rests on it (the reference of the truth)."""

    def __init__(self, target: Target, url: str, pad_origin: Sequence[float],
                 board_xyz_m: Sequence[float] = (0.0, 0.0, 0.0), board_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0),
                 camera_xyz_m: Sequence[float] = (0.0, 0.0, 0.0),
                 camera_rpy_deg: Sequence[float] = CAMERA_DOWN_RPY_DEG, truth_rate_hz: float = 50.0,
                 connect: bool = True) -> None:
        if len(pad_origin) != 3:
            raise UserError(f"sim: the pad origin needs latitude, longitude and altitude, got {list(pad_origin)}")
        self.chain = FrameChain(target, pose_from_xyz_rpy_deg(camera_xyz_m, camera_rpy_deg),
                                pose_from_xyz_rpy_deg(board_xyz_m, board_rpy_deg))
        self._T_map_in_target = self.chain.T_target_in_map.inverse()
        self._T_cam_in_base = self.chain.T_base_in_cam.inverse()
        self.link = TruthLink(url, (float(pad_origin[0]), float(pad_origin[1]), float(pad_origin[2])),
                              rate_hz=truth_rate_hz, name="sim-camera-truth")
        self._t0: float | None = None
        if connect:
            self.link.connect()
            self.wait_ready()

    def wait_ready(self, timeout_s: float = FIRST_STATE_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while self.link.history.latest() is None:
            if time.monotonic() > deadline:
                raise UserError(f"sim: no SIM_STATE from SITL at {self.link.url} within {timeout_s:g} s")
            time.sleep(0.05)

    def bind_clock(self, t0_wall_s: float) -> None:
        """Scene time 0 is wall time ``t0_wall_s`` (``time.time()`` clock)."""
        self._t0 = float(t0_wall_s)

    def base_in_map(self, t_wall: float) -> Pose:
        state = self.link.history.at(t_wall)
        if state is None:
            raise UserError("sim: no SITL truth yet")
        p_ned, R_ned_frd = state
        return Pose(orientation_ned_to_enu(R_ned_frd), ned_to_enu(p_ned))

    def pose(self, t: float) -> Pose:
        """``T_cam_in_target`` at scene time ``t`` (before :meth:`bind_clock`: now)."""
        t_wall = time.time() if self._t0 is None else self._t0 + t
        return self._T_map_in_target @ self.base_in_map(t_wall) @ self._T_cam_in_base

    def close(self) -> None:
        self.link.close()
