"""The autopilot's side of the link, simulated: :class:`~rpa_mavlink_bridge.sim.peer.AutopilotPeer` and the
``sim_autopilot`` executable built on it."""
