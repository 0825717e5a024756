"""The bridge's ROS inputs as vps_node publishes them, for tests and benchmarks.

:func:`pose_message` and :func:`vps_status_message` build them; the autopilot side is
:class:`rpa_sim.autopilot.peer.AutopilotPeer`, and :func:`vpe_with` waits there for one pose.
"""

from __future__ import annotations

from rpa_common.stamps import sec_nanosec


def pose_message(msg_type, stamp_ns: int, position=(1.0, 2.0, 3.0), q=(0.0, 0.0, 0.0, 1.0), cov=None,
                 frame: str = "map"):
    """A ``PoseWithCovarianceStamped`` or ``PoseStamped`` (``msg_type``) stamped ``stamp_ns``; ``cov``
    (6 x 6, row-major) fills the covariance when given."""
    m = msg_type()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = sec_nanosec(stamp_ns)
    p = m.pose.pose if hasattr(m.pose, "pose") else m.pose
    p.position.x, p.position.y, p.position.z = position
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = q
    if cov is not None:
        import numpy as np

        m.pose.covariance = [float(c) for c in np.asarray(cov).ravel()]
    return m


def vps_status_message(stamp_ns: int, reset_counter: int):
    """A VpsStatus of a detected, acquired board, stamped ``stamp_ns``."""
    from rpa_interfaces.msg import VpsStatus

    m = VpsStatus(detected=True, track_state="acquired", reset_counter=reset_counter)
    m.header.stamp.sec, m.header.stamp.nanosec = sec_nanosec(stamp_ns)
    return m


def vpe_with(peer, usec: int, timeout_s: float = 5.0):
    """The VISION_POSITION_ESTIMATE with ``usec`` that ``peer`` (an AutopilotPeer) received, waiting up to
    ``timeout_s``; AssertionError (with how many others came) when it does not come."""
    got = peer.wait_for("VISION_POSITION_ESTIMATE", where=lambda m: m.usec == usec, timeout_s=timeout_s)
    if not got:
        raise AssertionError(f"no VISION_POSITION_ESTIMATE with usec {usec}: "
                             f"{len(peer.messages('VISION_POSITION_ESTIMATE'))} others")
    return got[0]
