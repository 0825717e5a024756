"""Bring-up files: which processes to start, with which parameters (no rclpy).

A bring-up file is the suite's replacement for a launch file (``launch`` is not on
PyPI). It is YAML::

    namespace: ""            # optional, e.g. uav1 -> /uav1/vps/... (bringup --namespace replaces it)
    prefix_frames: true      # optional (default true): in a namespace, the vehicle's frame ids get it too
    env: {ROS_DOMAIN_ID: "7"}
    processes:
      - name: camera          # becomes the node name (__node:=camera)
        package: rpa_camera
        executable: camera_node
        params: {source: "0", width: 1280, height: 720, fps: 30.0}
        params_file: package://rpa_vision_bringup/config/vps_node.yaml   # optional
        args: []              # extra command-line arguments before --ros-args
        remaps: {}            # from: to
        respawn: true         # restart when it dies (backoff 1, 2, 4 ... 30 s)

``package://PKG/path`` resolves through the ament index to ``share/PKG/path``;
a relative path resolves against the bring-up file's folder.

**A fleet's TF tree.** In a namespace (``uav1``), every frame id that belongs to the vehicle
(:data:`rpa_common.names.VEHICLE_FRAMES`: ``odom``, ``base_link``, ``camera_optical_frame``) is
prefixed with it (``uav1/base_link``), so that vehicles sharing ``/tf`` do not give one
``base_link`` two parents; ``map``, ``board`` and ``target`` are the world's and stay shared. The
nodes' frame parameters (:data:`VEHICLE_FRAME_PARAMS`) are set to the prefixed frame unless the
file (``params`` or the ``params_file``) already gives them a frame of its own; ``prefix_frames:
false`` turns this off. The runner and the launch files both go through :func:`load`.
"""

from __future__ import annotations

from collections.abc import Container, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rpa_common.errors import UserError, read_user_bytes, read_user_file
from rpa_common.package_url import PackageNotFound, is_package_url, resolve_package_url

from rpa_common import names
from rpa_vision_bringup.runner import ProcessSpec


class BringupError(UserError):
    """A bring-up file that cannot be used."""


@dataclass
class Bringup:
    processes: list[ProcessSpec]
    respawn: dict[str, bool] = field(default_factory=dict)
    namespace: str = ""
    env: dict[str, str] = field(default_factory=dict)
    frame_prefix: str = ""  # what the vehicle's frame ids were prefixed with ("" = none)


def resolve_path(path: str, base: Path) -> Path:
    if is_package_url(path):
        try:
            return resolve_package_url(path)
        except PackageNotFound as exc:
            raise BringupError(f"{path}: {exc}") from None
    p = Path(path).expanduser()
    return p if p.is_absolute() else base / p


def load(path: str | Path, namespace: str | None = None) -> Bringup:
    """The checked bring-up file; ``namespace`` (e.g. ``uav2``) replaces the file's own."""
    path = Path(path)
    text = read_user_file(path, "bring-up file", BringupError)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BringupError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    return parse(data, path.parent, str(path), namespace)


VEHICLE_FRAME_PARAMS: dict[tuple[str, str], dict[str, str]] = {
    ("rpa_camera", "camera_node"): {"frame_id": names.CAMERA_FRAME},
    ("rpa_vps", "vps_node"): {"camera_frame_id": names.CAMERA_FRAME, "base_frame_id": names.BASE_FRAME,
                              "odom_frame_id": names.ODOM_FRAME},
    ("rpa_mavlink_bridge", "bridge_node"): {"attitude_frame_id": names.BASE_FRAME},
}
"""Per executable: the parameters that hold one of the vehicle's frame ids, with their defaults."""


def _file_params(path: Path, node: str) -> dict[str, Any]:
    """The parameters a ROS params file gives node ``node`` (sections ``/**``, ``node``, ``/**/node``)."""
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise BringupError(f"params_file {path}: cannot be read ({exc.__class__.__name__})") from None
    out: dict[str, Any] = {}
    if isinstance(data, Mapping):
        for key, sec in data.items():
            if str(key) in ("/**", node, f"/**/{node}") and isinstance(sec, Mapping):
                out.update(sec.get("ros__parameters") or {})
    return out


def _prefix_vehicle_frames(spec_key: tuple[str, str], params: dict[str, Any], file_params: Mapping[str, Any],
                           prefix: str) -> None:
    """Set each vehicle frame parameter of this executable to its ``prefix``-ed frame, in ``params``."""
    for name, default in VEHICLE_FRAME_PARAMS.get(spec_key, {}).items():
        value = params.get(name, file_params.get(name, default))
        if value in names.VEHICLE_FRAMES:
            params[name] = names.prefixed_frame(str(value), prefix)


_PROCESS_KEYS = {"name", "package", "executable", "params", "params_file", "args", "remaps", "respawn", "env"}


def _process(p: Any, where: str, base: Path, ns: str, taken: Container[str], prefix: str = "") -> ProcessSpec:
    """One checked ``processes`` entry (``where`` names it in errors; ``taken``: names used before)."""
    if not isinstance(p, Mapping):
        raise BringupError(f"{where} is not a mapping")
    bad = set(p) - _PROCESS_KEYS
    if bad:
        raise BringupError(f"{where}: unknown key(s) {', '.join(sorted(bad))}")
    for key in ("name", "package", "executable"):
        if not isinstance(p.get(key), str) or not p[key]:
            raise BringupError(f"{where}: '{key}' is required")
    if p["name"] in taken:
        raise BringupError(f"{where}: duplicate process name '{p['name']}'")
    args = [str(a) for a in p.get("args") or []]
    params = dict(p.get("params") or {})
    if not all(isinstance(k, str) for k in params):
        raise BringupError(f"{where}: parameter names must be strings")
    extra: list[str] = []
    file_params: dict[str, Any] = {}
    if p.get("params_file"):
        pf = resolve_path(str(p["params_file"]), base)
        read_user_bytes(pf, f"{where}: params_file", BringupError)  # missing, a device, too big: the node's
        # rcl would read it unbounded (or block on a FIFO)
        extra = ["--params-file", str(pf)]
        if prefix:
            file_params = _file_params(pf, p["name"])
    if prefix:
        _prefix_vehicle_frames((p["package"], p["executable"]), params, file_params, prefix)
    remaps = {str(k): str(v) for k, v in (p.get("remaps") or {}).items()}
    if ns:
        remaps["__ns"] = "/" + ns
    return ProcessSpec(p["name"], p["package"], p["executable"], params=params, args=args, remaps=remaps,
                       env={str(k): str(v) for k, v in (p.get("env") or {}).items()}, ros_args=extra)


def parse(data: Any, base: Path, source: str = "bring-up", namespace: str | None = None) -> Bringup:
    if not isinstance(data, Mapping) or not isinstance(data.get("processes"), list) or not data["processes"]:
        raise BringupError(f"{source}: needs a non-empty 'processes' list")
    unknown = set(data) - {"processes", "namespace", "env", "prefix_frames"}
    if unknown:
        raise BringupError(f"{source}: unknown key(s) {', '.join(sorted(unknown))}")
    given = namespace if namespace is not None else str(data.get("namespace") or "")
    try:
        ns = names.normalize_namespace(given).strip("/")
    except ValueError as exc:
        raise BringupError(f"{source}: {exc}") from None
    if not isinstance(data.get("prefix_frames", True), bool):
        raise BringupError(f"{source}: prefix_frames must be true or false")
    prefix = ns if data.get("prefix_frames", True) else ""
    env = {str(k): str(v) for k, v in (data.get("env") or {}).items()}
    procs: list[ProcessSpec] = []
    respawn: dict[str, bool] = {}
    for i, p in enumerate(data["processes"]):
        spec = _process(p, f"{source}: processes[{i}]", base, ns, respawn, prefix)
        procs.append(spec)
        respawn[spec.name] = bool(p.get("respawn", False))
    return Bringup(procs, respawn, ns, env, prefix)


CONFIG_ERROR_EXIT = 2
"""The exit code of a node that refused to start (``rpa_common.node_main``: a UserError, such as a
missing camera_info file): the runner and the launch files do not respawn it."""

RESPAWN_DELAY_S = 1.0  # launch_ros respawns after a fixed delay; the runner's first backoff step


def node_kwargs(b: Bringup) -> list[dict[str, Any]]:
    """Each process as the keyword arguments of ``launch_ros.actions.Node`` (no ``launch`` import).

    The launch files (``launch/*.launch.py``, through :mod:`rpa_vision_bringup.launch_file`) start
    exactly what the ``bringup`` runner starts: the same node name, ``--params-file`` (first) then
    the ``params`` (so they override it, as ``-p`` does), the remaps, the extra arguments and the
    environment. The file's namespace is given as ``namespace`` rather than the ``__ns`` remap the
    runner uses, so that a launch argument or a ``PushRosNamespace`` around it can change it.
    """
    out: list[dict[str, Any]] = []
    own_ns = ("__ns", "/" + b.namespace) if b.namespace else None
    for spec in b.processes:
        files: list[str] = []
        ros: list[str] = []
        it = iter(spec.ros_args)
        for a in it:
            if a == "--params-file":
                files.append(next(it))
            else:
                ros.append(a)
        kw: dict[str, Any] = {
            "package": spec.package, "executable": spec.executable, "name": spec.name,
            "namespace": b.namespace,
            "parameters": [*files, *([dict(spec.params)] if spec.params else [])],
            "remappings": [(k, v) for k, v in spec.remaps.items() if (k, v) != own_ns],
            "arguments": list(spec.args),
            "respawn": b.respawn[spec.name],
            "additional_env": {**b.env, **spec.env},
            "output": "screen",
        }
        if ros:
            kw["ros_arguments"] = ros
        if kw["respawn"]:
            kw["respawn_delay"] = RESPAWN_DELAY_S
        out.append(kw)
    return out
