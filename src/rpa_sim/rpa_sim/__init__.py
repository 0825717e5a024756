"""rpa_sim: what stands in for the world, kept apart from what flies (issue 25).

- :mod:`rpa_sim.render`: the renderer, trajectories, image effects and :class:`~rpa_sim.render.SimCamera`
  (frames with exact ground truth);
- :mod:`rpa_sim.camera_source`: the simulated camera as camera_node's ``source:=sim``, registered in the
  ament index (``rpa_camera__camera_sources``), so camera_node imports nothing of this package;
- :mod:`rpa_sim.calibration_views`: rendered calibration view sets for calibration tests and benches;
- :mod:`rpa_sim.autopilot`: the autopilot's side of the MAVLink link (``AutopilotPeer``) and the
  ``sim_autopilot`` executable (an ArduCopter stand-in);
- :mod:`rpa_sim.sim_flight`: the main job, ``./rpa sim``.

It may import rpa_camera, rpa_vps, rpa_mavlink_bridge, rpa_vision_bringup, rpa_common and rpa_interfaces;
none of them imports it (test/test_sim_contract.py).
"""
