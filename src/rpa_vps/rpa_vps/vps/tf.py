"""The TF tree vps_node broadcasts, as plain data (no rclpy): which frame is the parent of which,
and the pose of each child in its parent (``p_parent = R p_child + t``, tf2's convention).

Static (``/tf_static``, latched)::

    map ──► board ──► target              (the board's placement; target = OpenCV's object frame)
    map ──► odom                          (identity; only when the vehicle is published under odom)
    base_link ──► camera_optical_frame    (the camera extrinsics)

Dynamic (``/tf``, one per accepted pose, stamped with the image): ``map ──► base_link`` from the
VPS, or ``odom ──► base_link`` (REP-105 names) when ``tf_vehicle_parent`` is ``odom``. The VPS
measures base_link against the board without drift, so odom coincides with map here.

ArduPilot's DDS interface takes external odometry as a TFMessage on ``/ap/tf`` whose transform goes
from ``odom`` to ``base_link``: it compares both frame ids with ``strcmp`` and ignores any other
transform (``AP_DDS_External_Odom::is_odometry_frame``), so those names are fixed here, not
parameters. Its reader is best effort, volatile, keep last 5 (``AP_DDS_Topic_Table.h``).
"""

from __future__ import annotations

from dataclasses import dataclass

from rpa_common.geometry import Pose

from rpa_common import names

AP_TF_TOPIC = names.AP_TF
"""The topic ArduPilot's DDS client subscribes for external odometry (``rt/ap/tf`` in DDS)."""
AP_ODOM_FRAME = names.ODOM_FRAME
AP_BASE_FRAME = names.BASE_FRAME

VEHICLE_PARENTS = (names.MAP_FRAME, names.ODOM_FRAME)
"""``tf_vehicle_parent``: which frame base_link hangs from on /tf."""


@dataclass(frozen=True)
class FrameIds:
    """The frame ids of the tree (REP-105 names by default)."""

    map: str = names.MAP_FRAME
    odom: str = names.ODOM_FRAME
    base_link: str = names.BASE_FRAME
    camera: str = names.CAMERA_FRAME
    board: str = names.BOARD_FRAME
    target: str = names.TARGET_FRAME

    def check(self) -> None:
        """Each id non-empty, without a leading ``/`` (tf2 refuses those), and all different."""
        ids = [self.map, self.odom, self.base_link, self.camera, self.board, self.target]
        for name in ids:
            if not name or name.startswith("/") or name != name.strip():
                raise ValueError(f"frame id {name!r}: must be non-empty, without a leading '/' or spaces")
        if len(set(ids)) != len(ids):
            raise ValueError(f"frame ids must all differ, got {ids}")


@dataclass(frozen=True)
class Transform:
    """``child`` in ``parent``: ``p_parent = pose.R @ p_child + pose.t``."""

    parent: str
    child: str
    pose: Pose


def static_transforms(ids: FrameIds, T_cam_in_base: Pose, T_board_in_map: Pose, T_target_in_board: Pose,
                      vehicle_parent: str = "map") -> list[Transform]:
    """The latched part of the tree: extrinsics, the board's placement, and map -> odom when used."""
    if vehicle_parent not in VEHICLE_PARENTS:
        raise ValueError(f"vehicle parent must be one of {VEHICLE_PARENTS}, got {vehicle_parent!r}")
    out = [
        Transform(ids.base_link, ids.camera, T_cam_in_base),
        Transform(ids.map, ids.board, T_board_in_map),
        Transform(ids.board, ids.target, T_target_in_board),
    ]
    if vehicle_parent == "odom":
        out.append(Transform(ids.map, ids.odom, Pose.identity()))
    return out


def vehicle_transform(ids: FrameIds, T_base_in_map: Pose, vehicle_parent: str = "map") -> Transform:
    """base_link under map (or odom, which coincides with map) from the VPS vehicle pose."""
    if vehicle_parent not in VEHICLE_PARENTS:
        raise ValueError(f"vehicle parent must be one of {VEHICLE_PARENTS}, got {vehicle_parent!r}")
    parent = ids.map if vehicle_parent == "map" else ids.odom
    return Transform(parent, ids.base_link, T_base_in_map)


def ap_external_odom(T_base_in_map: Pose) -> Transform:
    """The transform ArduPilot's AP_DDS takes as external odometry: ``odom`` -> ``base_link``
    (FLU in an x-forward/y-left/z-up odom; ArduPilot turns it into NED itself)."""
    return Transform(AP_ODOM_FRAME, AP_BASE_FRAME, T_base_in_map)
