"""QoS profiles of the suite, in one place.

- Images and camera_info: sensor-data QoS (best effort, keep last 5, volatile):
  a late frame is worthless, and a slow subscriber must never stall the camera.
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
"""Images, camera_info: best effort, keep last 5."""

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
