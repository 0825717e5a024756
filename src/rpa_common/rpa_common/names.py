"""The suite's topic and frame names, in one home (no rclpy).

Every node, the recorder's defaults, the analysis and the simulated flight import their names
from here, so that a rename is one edit and a namespaced bring-up cannot silently miss one.

Topics are **relative** (``vps/target/pose``): a node started in namespace ``/uav1`` publishes
``/uav1/vps/target/pose``, and two vehicles on one DDS domain do not mix. The exceptions are
absolute by the convention of their tools: ``/diagnostics`` (diagnostic_aggregator),
``/tf`` and ``/tf_static`` (tf2: one tree; a fleet keeps its vehicles apart by frame ids, see
:func:`prefixed_frame`) and ``/clock`` (ROS time). ``ap/tf``, where ArduPilot's AP_DDS reads its
external odometry, is relative: at the root it is AP_DDS's ``/ap/tf``, and in a fleet each
vehicle's is its own (``/uav1/ap/tf``), so that one autopilot never takes another's odometry.

Frame ids follow REP-105 / REP-103. A vehicle's own frames can carry a prefix
(``uav1/base_link``) so that several vehicles share one tf tree; ``map``, ``board`` and
``target`` are the world's and stay shared.
"""

from __future__ import annotations

# --- camera_node ------------------------------------------------------------------------------
CAMERA_IMAGE = "camera/image_raw"
CAMERA_IMAGE_COMPRESSED = "camera/image_raw/compressed"
CAMERA_INFO = "camera/camera_info"
CAMERA_GROUND_TRUTH = "camera/ground_truth/target_pose"
"""Sim (and replayed) ground truth: the target in the camera optical frame."""

# --- vps_node ---------------------------------------------------------------------------------
VPS_TARGET_POSE = "vps/target/pose"
VPS_TARGET_POSE_COV = "vps/target/pose_cov"
VPS_VEHICLE_POSE = "vps/vehicle/pose"
VPS_VEHICLE_POSE_COV = "vps/vehicle/pose_cov"
VPS_STATUS = "vps/status"

# --- bridge_node (autopilot feedback) ---------------------------------------------------------
AUTOPILOT_STATE = "autopilot/state"
AUTOPILOT_EKF_STATUS = "autopilot/ekf_status"
AUTOPILOT_LOCAL_POSITION = "autopilot/local_position"
AUTOPILOT_STATUSTEXT = "autopilot/statustext"
AUTOPILOT_IMU = "autopilot/imu"
"""sensor_msgs/Imu: the autopilot's attitude (FLU in ENU) and body rates, stamped on ROS time (TIMESYNC)."""

# --- cnn_node ---------------------------------------------------------------------------------
CNN_IMAGE_IN = "image_in"
CNN_CLASSIFICATION = "classification"
CNN_VISION_INFO = "vision_info"
CNN_OVERLAY = "overlay"

# --- ArduPilot's AP_DDS -----------------------------------------------------------------------
AP_TF = "ap/tf"
"""AP_DDS external odometry (``rt/ap/tf`` in DDS at the root namespace; per vehicle in a fleet)."""

# --- absolute by their tools' convention ------------------------------------------------------
DIAGNOSTICS = "/diagnostics"
TF = "/tf"
TF_STATIC = "/tf_static"
CLOCK = "/clock"

# --- frame ids --------------------------------------------------------------------------------
MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
CAMERA_FRAME = "camera_optical_frame"
BOARD_FRAME = "board"
TARGET_FRAME = "target"

VEHICLE_FRAMES = (ODOM_FRAME, BASE_FRAME, CAMERA_FRAME)
"""The frames that belong to one vehicle (prefixed in a fleet); the rest are the world's."""


def normalize_namespace(namespace: str) -> str:
    """``uav1``, ``/uav1/`` -> ``/uav1``; ``""`` and ``/`` -> ``""`` (the root). Raises ValueError
    for names ROS would refuse (empty tokens, characters outside ``[A-Za-z0-9_]``, a leading digit)."""
    tokens = [t for t in namespace.strip().strip("/").split("/")] if namespace.strip().strip("/") else []
    for tok in tokens:
        if not tok or not (tok[0].isalpha() or tok[0] == "_") or not all(c.isalnum() or c == "_" for c in tok):
            raise ValueError(f"namespace {namespace!r}: each part must be letters, digits and '_', "
                             "not starting with a digit")
    return "".join(f"/{t}" for t in tokens)


def resolve(name: str, namespace: str = "") -> str:
    """The absolute topic a node in ``namespace`` uses for ``name``: relative names go under the
    namespace, absolute ones (``/diagnostics``, ``/tf``) stay as they are."""
    if name.startswith("/"):
        return name
    return f"{normalize_namespace(namespace)}/{name}"


def prefixed_frame(frame: str, prefix: str = "") -> str:
    """``base_link`` with prefix ``uav1`` -> ``uav1/base_link`` (tf2 frame ids have no leading
    ``/``); an empty prefix leaves the frame as it is."""
    prefix = prefix.strip().strip("/")
    return f"{prefix}/{frame}" if prefix else frame
