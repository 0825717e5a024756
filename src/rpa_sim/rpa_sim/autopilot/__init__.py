"""The autopilot's side of the link, simulated: :class:`~rpa_sim.autopilot.peer.AutopilotPeer` and the
``sim_autopilot`` executable built on it."""
