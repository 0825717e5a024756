"""Shared ROS-shell helpers of the rpa-vision suite.

Only the thin node layer uses these: the package cores stay free of rclpy.

- :mod:`rpa_common.errors`      -- ``UserError``, the base of every error a user can cause.
- :mod:`rpa_common.cli`         -- ``cli_main``: one readable line and a non-zero exit, never a traceback.
- :mod:`rpa_common.node_main`   -- ``run_node``: ``--help``, rclpy init, spin and clean shutdown.
- :mod:`rpa_common.diagnostics` -- ``Diagnostics``: counters and values published on ``/diagnostics``.
- :mod:`rpa_common.qos`         -- the suite's QoS profiles (sensor data for images, reliable for poses).
- :mod:`rpa_common.params`      -- ``declare``: parameters with descriptors, ranges and validation.
"""
