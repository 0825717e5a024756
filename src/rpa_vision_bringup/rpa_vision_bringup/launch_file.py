"""``ros2 launch`` for the bring-up YAML files: the YAML is the one source, read at launch time.

Every ``launch/X.launch.py`` of this package is the same few lines: it passes its own path to
:func:`describe`, which loads ``config/X.yaml`` beside it (``share/rpa_vision_bringup/config``
once installed, ``src/rpa_vision_bringup/config`` in the tree) through
:mod:`rpa_vision_bringup.bringup_config` (the parser the ``bringup`` runner uses), and turns
each process into a ``launch_ros.actions.Node`` (:func:`bringup_config.node_kwargs`). Editing
the YAML changes both; there is nothing to regenerate::

    ros2 launch rpa_vision_bringup pi_vps.launch.py                 # as bringup pi_vps.yaml
    ros2 launch rpa_vision_bringup pi_vps.launch.py namespace:=uav1
    ros2 launch rpa_vision_bringup pi_vps.launch.py dds_profile:=/path/fastdds_allow.xml

Launch arguments:

- ``namespace``: the namespace of every node (default: the YAML's ``namespace``); as under the
  runner, it also prefixes the vehicle's frame ids (``uav1/base_link``; see
  :mod:`rpa_vision_bringup.bringup_config`), so the YAML is read again once the argument is known
  (an ``OpaqueFunction``);
- ``dds_profile``: ``FASTRTPS_DEFAULT_PROFILES_FILE`` for every node (default: the
  environment's, else the shipped ``config/fastdds_shm.xml``: shared memory, loopback only,
  as ``./rpa`` sets it), unless the YAML's ``env`` sets it.

As under the runner, a process marked ``respawn`` is restarted (after
:data:`bringup_config.RESPAWN_DELAY_S`; launch has no growing backoff) unless it exits with code
2 (it refused its configuration: the launch shuts down rather than respawn it every second), and
any other process exiting shuts the whole launch down. ``launch``/``launch_ros`` are imported only here, when
``ros2 launch`` calls the launch file; they are not on PyPI (see ``docs/deploy.md``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rpa_vision_bringup.bringup_config import CONFIG_ERROR_EXIT, load, node_kwargs
from rpa_vision_bringup.dds_profile import SHIPPED

LAUNCH_SUFFIX = ".launch.py"
DDS_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"


def config_for(launch_file: str | Path) -> Path:
    """``<dir>/launch/X.launch.py`` -> ``<dir>/config/X.yaml``."""
    p = Path(launch_file)
    if not p.name.endswith(LAUNCH_SUFFIX):
        raise ValueError(f"not a launch file name (*{LAUNCH_SUFFIX}): {p}")
    return p.parent.parent / "config" / (p.name.removesuffix(LAUNCH_SUFFIX) + ".yaml")


def describe(launch_file: str | Path) -> Any:
    """The ``LaunchDescription`` of the bring-up YAML that belongs to ``launch_file``."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import EnvironmentVariable

    yaml_path = config_for(launch_file)
    b = load(yaml_path)  # a bad file fails here, before anything starts
    entities: list[Any] = [
        DeclareLaunchArgument("namespace", default_value=b.namespace,
                              description=f"namespace of every node (default: {yaml_path.name}'s)"),
        DeclareLaunchArgument("dds_profile",
                              default_value=EnvironmentVariable(DDS_ENV, default_value=str(yaml_path.parent / SHIPPED)),
                              description=f"{DDS_ENV} of every node (default: the environment's, else the shipped "
                                          f"{SHIPPED}: shared memory, loopback only)"),
    ]
    entities.append(OpaqueFunction(function=_nodes, args=[yaml_path]))
    return LaunchDescription(entities)


def _nodes(context: Any, yaml_path: Path) -> list[Any]:
    """The nodes, once the ``namespace`` argument is known: the file loaded in that namespace."""
    from launch.actions import Shutdown
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    b = load(yaml_path, LaunchConfiguration("namespace").perform(context))
    out = []
    for kw in node_kwargs(b):
        kw["additional_env"] = {DDS_ENV: LaunchConfiguration("dds_profile"), **kw["additional_env"]}
        if not kw["respawn"]:
            kw["on_exit"] = Shutdown(reason=f"{kw['name']} exited (not marked respawn in {yaml_path.name})")
        else:
            kw["on_exit"] = _refusal_shuts_down(kw["name"])
        out.append(Node(**kw))
    return out


def _refusal_shuts_down(name: str) -> Any:
    """``on_exit`` of a respawned node: an exit with code 2 (it refused its configuration, e.g. a
    missing camera_info file) shuts the launch down instead of respawning it every second; the
    shutdown ends the respawn delay before the respawn happens (launch's ``ExecuteLocal``)."""
    from launch.actions import Shutdown

    def on_exit(event: Any, context: Any) -> Any:
        if event.returncode == CONFIG_ERROR_EXIT:
            return Shutdown(reason=f"{name} refused to start (exit code 2, see its last line); not respawning it")
        return None

    return on_exit
