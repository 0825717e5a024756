"""QoS profiles of the suite, in one place.

- Images and camera_info, as REP-2003 has them: the driver (camera_node) *publishes* reliable,
  volatile (:data:`DRIVER_QOS`, the system default's policies, so RViz, image_proc and
  ``ros2 topic echo`` at their defaults receive them); every consumer (vps_node, cnn_node,
  monitor, recorder, live calibration) *subscribes* with sensor-data QoS (:data:`SENSOR_QOS`,
  best effort, keep last 5): a late frame is worthless, and a best-effort reader never makes
  the camera wait or resend. A reliable writer matches a best-effort reader (best effort is
  what that pair gets). Measured: test/bench/bench_image_qos.py, table in
  src/rpa_camera/docs/camera_node.md.
- Poses, status and commands: reliable, keep last 10, volatile.
- Latched configuration (e.g. camera_info for late joiners is *not* latched here,
  it is republished with every image, as camera drivers do).
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

SENSOR_QOS: QoSProfile = qos_profile_sensor_data
"""Subscribing to images and camera_info (and publishing derived images): best effort, keep last 5."""

DRIVER_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    durability=DurabilityPolicy.VOLATILE,
)
"""Publishing raw sensor data (camera_node's images, camera_info, compressed images), REP-2003:
the system default's reliable, volatile policies, with the history spelled out rather than left
to the RMW: keep last 5, as deep as a :data:`SENSOR_QOS` reader, so that a slow reliable reader
is sent the newest frames and a keep-last writer never blocks on it."""

RELIABLE_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    durability=DurabilityPolicy.VOLATILE,
)
"""Poses, status, telemetry: reliable, shallow."""

LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Rarely changing state a late subscriber still needs (e.g. the EKF origin sent)."""

AP_TF_QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT,
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    durability=DurabilityPolicy.VOLATILE,
)
"""ArduPilot's AP_DDS external-odometry reader on ``/ap/tf``, as AP_DDS_Topic_Table.h declares it:
best effort, volatile, keep last 5 (vps_node's ``publish_ap_tf``)."""
