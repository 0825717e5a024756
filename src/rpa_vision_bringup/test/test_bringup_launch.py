"""The launch files (``launch/*.launch.py``) start what the bring-up YAML says, and nothing drifts.

``launch``/``launch_ros`` are not on PyPI, so the launch files run here against a minimal stand-in
pair injected through ``sys.modules``: each class records its constructor's keyword arguments and
has the real constructor's signature (Jazzy), so a keyword the real class would reject fails here
too. The signatures, from the Jazzy sources:

- ``launch_ros/actions/node.py``: ``Node(self, *, executable, package=None, name=None,
  namespace=None, exec_name=None, parameters=None, remappings=None, ros_arguments=None,
  arguments=None, **kwargs)``, the kwargs going to ``ExecuteProcess`` and on to
  ``launch/actions/execute_local.py``: ``ExecuteLocal(self, *, process_description, shell,
  sigterm_timeout, sigkill_timeout, emulate_tty, output='log', output_format, cached_output,
  log_cmd, on_exit=None, respawn=False, respawn_delay=None, respawn_max_retries=-1, **kwargs)``;
  ``ExecuteProcess`` itself adds ``cmd, prefix, name, cwd, env, additional_env``;
- ``launch/actions/declare_launch_argument.py``: ``DeclareLaunchArgument(self, name, *,
  default_value=None, description=None, choices=None, **kwargs)``;
- ``launch/substitutions/launch_configuration.py``: ``LaunchConfiguration(self, variable_name,
  *, default=None)``; ``environment_variable.py``: ``EnvironmentVariable(self, name, *,
  default_value='')``; ``launch/actions/shutdown_action.py``: ``Shutdown(self, *,
  reason='reason not given', **kwargs)``; ``launch/actions/opaque_function.py``:
  ``OpaqueFunction(self, *, function, args=None, kwargs=None, **left_over_kwargs)``, whose
  ``function(context, *args, **kwargs)`` returns the actions, and ``LaunchConfiguration.perform(context)``
  is ``context.launch_configurations[variable_name]``; ``launch/launch_description.py``:
  ``LaunchDescription(self, initial_entities=None, *, deprecated_reason=None)``.

The expected values come from the YAML itself (``yaml.safe_load``) and the ament index, not
from the code under test.
"""

from __future__ import annotations

import ast
import shutil
import sys
import textwrap
import types
from pathlib import Path

import pytest
import yaml
from rpa_common.package_url import resolve_package_url

from rpa_vision_bringup.bringup_config import RESPAWN_DELAY_S, BringupError, load

PKG = Path(__file__).resolve().parents[1]
CONFIG = PKG / "config"
LAUNCH = PKG / "launch"
SUFFIX = ".launch.py"

# What ExecuteProcess / ExecuteLocal accept besides Node's own arguments (Jazzy).
EXECUTE_KWARGS = {"cmd", "prefix", "name", "cwd", "env", "additional_env", "shell", "sigterm_timeout",
                  "sigkill_timeout", "emulate_tty", "output", "output_format", "cached_output", "log_cmd",
                  "on_exit", "respawn", "respawn_delay", "respawn_max_retries"}


class _Recorded:
    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.__dict__})"


class LaunchDescription(_Recorded):
    def __init__(self, initial_entities=None, *, deprecated_reason=None):
        self.entities = list(initial_entities or [])


class DeclareLaunchArgument(_Recorded):
    def __init__(self, name, *, default_value=None, description=None, choices=None, **kwargs):
        self.name, self.default_value, self.description = name, default_value, description


class Shutdown(_Recorded):
    def __init__(self, *, reason="reason not given", **kwargs):
        self.reason = reason


class OpaqueFunction(_Recorded):
    def __init__(self, *, function, args=None, kwargs=None, **left_over_kwargs):
        self.function, self.args, self.kwargs = function, list(args or []), dict(kwargs or {})


class LaunchContext:
    def __init__(self, launch_configurations):
        self.launch_configurations = dict(launch_configurations)


class LaunchConfiguration(_Recorded):
    def __init__(self, variable_name, *, default=None):
        self.variable_name, self.default = variable_name, default

    def perform(self, context):
        return context.launch_configurations[self.variable_name]

    def __eq__(self, other):
        return isinstance(other, LaunchConfiguration) and other.variable_name == self.variable_name

    __hash__ = None


class EnvironmentVariable(_Recorded):
    def __init__(self, name, *, default_value=""):
        self.name, self.default_value = name, default_value


class Node(_Recorded):
    def __init__(self, *, executable, package=None, name=None, namespace=None, exec_name=None, parameters=None,
                 remappings=None, ros_arguments=None, arguments=None, **kwargs):
        unknown = set(kwargs) - EXECUTE_KWARGS
        if unknown:
            raise TypeError(f"ExecuteProcess got unexpected keyword arguments {sorted(unknown)}")
        self.kw = {"executable": executable, "package": package, "name": name, "namespace": namespace,
                   "exec_name": exec_name, "parameters": parameters, "remappings": remappings,
                   "ros_arguments": ros_arguments, "arguments": arguments, **kwargs}


@pytest.fixture
def fake_launch(monkeypatch):
    mods = {
        "launch": {"LaunchDescription": LaunchDescription},
        "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument, "Shutdown": Shutdown,
                           "OpaqueFunction": OpaqueFunction},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration,
                                 "EnvironmentVariable": EnvironmentVariable},
        "launch_ros": {},
        "launch_ros.actions": {"Node": Node},
    }
    for name, attrs in mods.items():
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, m)
    sys.modules["launch"].actions = sys.modules["launch.actions"]
    sys.modules["launch"].substitutions = sys.modules["launch.substitutions"]
    sys.modules["launch_ros"].actions = sys.modules["launch_ros.actions"]


def run_launch_file(path: Path) -> LaunchDescription:
    """What ``ros2 launch`` does with a Python launch file: load it as a module from its path, call
    ``generate_launch_description()``."""
    ns: dict = {"__file__": str(path), "__name__": path.name.removesuffix(SUFFIX)}
    exec(compile(path.read_text(), str(path), "exec"), ns)
    return ns["generate_launch_description"]()


def bringup_yamls() -> list[Path]:
    return sorted(p for p in CONFIG.glob("*.yaml") if isinstance(yaml.safe_load(p.read_text()), dict)
                  and "processes" in yaml.safe_load(p.read_text()))


def split(ld: LaunchDescription, **given: str) -> tuple[dict[str, DeclareLaunchArgument], list[dict]]:
    """The declared arguments, and the nodes as ``ros2 launch`` would start them: each argument is
    its default unless ``given`` (``namespace="uav2"`` as ``namespace:=uav2``), then the opaque
    functions run with that context."""
    args = {e.name: e for e in ld.entities if isinstance(e, DeclareLaunchArgument)}
    funcs = [e for e in ld.entities if isinstance(e, OpaqueFunction)]
    assert len(args) + len(funcs) == len(ld.entities), ld.entities
    context = LaunchContext({**{k: a.default_value for k, a in args.items()}, **given})
    made = [a for f in funcs for a in f.function(context, *f.args, **f.kwargs)]
    assert all(isinstance(a, Node) for a in made), made
    return args, [a.kw for a in made]


def test_every_bringup_yaml_has_a_launch_file_and_every_launch_file_a_yaml():
    yamls = {p.stem for p in bringup_yamls()}
    launches = {p.name.removesuffix(SUFFIX) for p in LAUNCH.glob(f"*{SUFFIX}")}
    assert yamls, "no bring-up YAML found in config/"
    assert yamls == launches
    assert not [p for p in LAUNCH.iterdir() if not p.name.endswith(SUFFIX)]


def test_launch_files_are_one_generic_text_that_parses():
    files = sorted(LAUNCH.glob(f"*{SUFFIX}"))
    texts = {p.read_text() for p in files}
    assert len(texts) == 1, "the launch files differ: the YAML must be their only source"
    for p in files:
        tree = ast.parse(p.read_text(), str(p))
        compile(tree, str(p), "exec")
        funcs = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
        assert funcs == ["generate_launch_description"]


def test_installed_launch_files_find_their_yaml_in_the_share(fake_launch):
    """setup.py installs launch/ beside config/ in share/rpa_vision_bringup: run the installed copies."""
    for yaml_path in bringup_yamls():
        installed = resolve_package_url(f"package://rpa_vision_bringup/launch/{yaml_path.stem}{SUFFIX}")
        assert installed.is_file(), f"{installed} not installed (setup.py data_files)"
        _, nodes = split(run_launch_file(installed))
        assert [n["name"] for n in nodes] == [p["name"] for p in yaml.safe_load(yaml_path.read_text())["processes"]]


@pytest.mark.parametrize("yaml_path", bringup_yamls(), ids=lambda p: p.name)
def test_shipped_launch_file_starts_exactly_the_yaml(fake_launch, yaml_path):
    raw = yaml.safe_load(yaml_path.read_text())
    args, nodes = split(run_launch_file(LAUNCH / (yaml_path.stem + SUFFIX)))
    assert args["namespace"].default_value == (raw.get("namespace") or "").strip("/")
    dds = args["dds_profile"].default_value
    assert isinstance(dds, EnvironmentVariable) and dds.name == "FASTRTPS_DEFAULT_PROFILES_FILE"
    assert Path(dds.default_value) == CONFIG / "fastdds_shm.xml" and Path(dds.default_value).is_file()
    assert [n["name"] for n in nodes] == [p["name"] for p in raw["processes"]]
    for node, proc in zip(nodes, raw["processes"], strict=True):
        assert (node["package"], node["executable"]) == (proc["package"], proc["executable"])
        assert node["namespace"] == (raw.get("namespace") or "").strip("/")
        files = [str(resolve_package_url(proc["params_file"]))] if proc.get("params_file") else []
        assert node["parameters"] == files + ([proc["params"]] if proc.get("params") else [])
        for f in files:
            assert Path(f).is_file(), f
        assert node["remappings"] == list((proc.get("remaps") or {}).items())
        assert node["arguments"] == [str(a) for a in proc.get("args") or []]
        assert node["ros_arguments"] is None
        assert node["respawn"] is bool(proc.get("respawn", False))
        if node["respawn"]:
            assert node["respawn_delay"] == RESPAWN_DELAY_S
            # a start-up refusal (exit 2) shuts the launch down instead of respawning it; a crash respawns
            refused = node["on_exit"](types.SimpleNamespace(returncode=2), None)
            assert isinstance(refused, Shutdown) and proc["name"] in refused.reason
            assert node["on_exit"](types.SimpleNamespace(returncode=1), None) is None
            assert node["on_exit"](types.SimpleNamespace(returncode=-9), None) is None
        else:
            assert isinstance(node["on_exit"], Shutdown) and proc["name"] in node["on_exit"].reason
        env = {**(raw.get("env") or {}), **(proc.get("env") or {})}
        assert node["additional_env"] == {"FASTRTPS_DEFAULT_PROFILES_FILE": LaunchConfiguration("dds_profile"),
                                          **{str(k): str(v) for k, v in env.items()}}
        assert node["output"] == "screen"


def test_pi_vps_launch_file_concretely(fake_launch):
    """The Pi bring-up, spelled out: a hand-written expectation, in case both YAML readers agreed on a mistake."""
    _, nodes = split(run_launch_file(LAUNCH / "pi_vps.launch.py"))
    by = {n["name"]: n for n in nodes}
    assert list(by) == ["camera", "vps_node", "mavlink_bridge", "recorder"]
    assert by["camera"]["package"] == "rpa_camera" and by["camera"]["executable"] == "camera_node"
    assert by["camera"]["parameters"][0]["source"] == "0" and by["camera"]["parameters"][0]["width"] == 1280
    assert by["vps_node"]["parameters"][0].endswith("share/rpa_vps/config/vps_node.yaml")
    assert by["vps_node"]["parameters"][1]["board_inner_cols"] == 8
    assert by["mavlink_bridge"]["parameters"] == [str(resolve_package_url(
        "package://rpa_mavlink_bridge/config/bridge_node.yaml"))]
    assert [n["respawn"] for n in nodes] == [True, True, True, False]


def _tree(tmp_path: Path, name: str, text: str) -> Path:
    """A package share in miniature: launch/<name>.launch.py (the shipped text) + config/<name>.yaml."""
    (tmp_path / "launch").mkdir(exist_ok=True)
    (tmp_path / "config").mkdir(exist_ok=True)
    launch = tmp_path / "launch" / f"{name}{SUFFIX}"
    shutil.copy(LAUNCH / "pi_vps.launch.py", launch)
    (tmp_path / "config" / f"{name}.yaml").write_text(textwrap.dedent(text))
    return launch


def test_namespace_env_remaps_args_and_params_file_order(fake_launch, tmp_path):
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "mon.yaml").write_text("mon:\n  ros__parameters: {expected_fps: 5.0}\n")
    launch = _tree(tmp_path, "uav", """
        namespace: /uav1/
        env: {ROS_DOMAIN_ID: "7", FASTRTPS_DEFAULT_PROFILES_FILE: /etc/rpa/dds.xml}
        processes:
          - name: mon
            package: rpa_vision_bringup
            executable: flight_monitor
            params_file: mon.yaml
            params: {expected_fps: 15.0}
            remaps: {camera/image_raw: /uav1/cam/image, __ns: /ignored}
            args: [--flag, 3]
            env: {RPA_X: 1}
            respawn: true
    """)
    args, nodes = split(run_launch_file(launch))
    assert args["namespace"].default_value == "uav1"
    [n] = nodes
    # the params file first, then the dict: the last definition wins, as -p over --params-file
    assert n["parameters"] == [str(tmp_path / "config" / "mon.yaml"), {"expected_fps": 15.0}]
    # the YAML's namespace becomes Node(namespace=...), not a remap; the user's remaps stay, in order
    assert n["remappings"] == [("camera/image_raw", "/uav1/cam/image")]
    assert n["arguments"] == ["--flag", "3"]
    # a YAML that sets the DDS profile wins over the launch argument
    assert n["additional_env"] == {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/rpa/dds.xml", "ROS_DOMAIN_ID": "7",
                                   "RPA_X": "1"}
    # and the runner, from the same file, starts the same thing
    spec = load(launch.parent.parent / "config" / "uav.yaml").processes[0]
    assert spec.remaps == {"camera/image_raw": "/uav1/cam/image", "__ns": "/uav1"}
    assert list(spec.ros_args) == ["--params-file", n["parameters"][0]]


def test_a_user_ns_remap_without_a_yaml_namespace_is_kept(fake_launch, tmp_path):
    launch = _tree(tmp_path, "x", """
        processes:
          - {name: mon, package: rpa_vision_bringup, executable: flight_monitor, remaps: {__ns: /fixed}}
    """)
    _, [n] = split(run_launch_file(launch))
    assert n["remappings"] == [("__ns", "/fixed")] and n["parameters"] == []


@pytest.mark.parametrize(("text", "msg"), [
    ("processes: [{name: a, package: p}]", "'executable' is required"),
    ("processes:\n  - {name: a, package: p, executable: e, params_file: missing.yaml}", "params_file not found"),
    ("processes: [", "not valid YAML"),
])
def test_a_bad_yaml_fails_the_launch_with_the_runners_message(fake_launch, tmp_path, text, msg):
    launch = _tree(tmp_path, "bad", text)
    with pytest.raises(BringupError, match=msg):
        run_launch_file(launch)


def test_a_launch_file_without_its_yaml_says_which_file(fake_launch, tmp_path):
    (tmp_path / "launch").mkdir()
    launch = tmp_path / "launch" / f"gone{SUFFIX}"
    shutil.copy(LAUNCH / "pi_vps.launch.py", launch)
    with pytest.raises(BringupError, match=r"config/gone\.yaml"):
        run_launch_file(launch)


def test_a_namespace_prefixes_the_vehicle_frames_in_launch_and_runner_alike(fake_launch):
    """pi_vps with namespace:=uav2 (launch) and --namespace uav2 (runner): the camera's, vps_node's and the
    bridge's vehicle frames become uav2/..., map and the board stay shared, and both start the same."""
    from rpa_vision_bringup.runner import ProcessSpec

    _, plain = split(run_launch_file(LAUNCH / "pi_vps.launch.py"))
    _, fleet = split(run_launch_file(LAUNCH / "pi_vps.launch.py"), namespace="uav2")
    by = {n["name"]: n for n in fleet}
    assert all(n["namespace"] == "uav2" for n in fleet)
    frames = {name: {k: v for d in by[name]["parameters"] if isinstance(d, dict) for k, v in d.items()
                     if k.endswith("frame_id")} for name in by}
    assert frames["camera"] == {"frame_id": "uav2/camera_optical_frame"}
    assert frames["vps_node"] == {"camera_frame_id": "uav2/camera_optical_frame", "base_frame_id": "uav2/base_link",
                                  "odom_frame_id": "uav2/odom"}  # map_frame_id / board_frame_id: the file's
    assert frames["mavlink_bridge"] == {"attitude_frame_id": "uav2/base_link"}
    assert frames["recorder"] == {}
    # without a namespace nothing is prefixed (the camera's frame_id is the file's own)
    assert {k: v for n in plain for d in n["parameters"] if isinstance(d, dict) for k, v in d.items()
            if k.endswith("frame_id")} == {"frame_id": "camera_optical_frame"}
    # the runner: the same -p values, after the params file (so they win over it)
    specs = {s.name: s for s in load(CONFIG / "pi_vps.yaml", "uav2").processes}
    for name, node in by.items():
        spec: ProcessSpec = specs[name]
        assert spec.params == ({} if len(node["parameters"]) == len(spec.ros_args) // 2
                               else node["parameters"][-1])
        assert spec.remaps["__ns"] == "/uav2"


def test_frames_the_file_names_itself_are_kept_and_prefix_frames_false_turns_it_off(tmp_path):
    (tmp_path / "vps.yaml").write_text("/**:\n  ros__parameters: {base_frame_id: body, odom_frame_id: odom}\n")
    text = """
        namespace: uav1
        processes:
          - {name: vps_node, package: rpa_vps, executable: vps_node, params_file: vps.yaml,
             params: {camera_frame_id: uav1/cam}}
    """
    b = load(_yaml(tmp_path, "a.yaml", text))
    assert b.frame_prefix == "uav1"
    # the file's own frames (body, uav1/cam) stay; odom, a vehicle frame, is prefixed
    assert b.processes[0].params == {"camera_frame_id": "uav1/cam", "odom_frame_id": "uav1/odom"}
    with_flag = text.replace("namespace: uav1", "namespace: uav1\n        prefix_frames: FLAG")
    off = load(_yaml(tmp_path, "b.yaml", with_flag.replace("FLAG", "false")))
    assert off.frame_prefix == "" and off.processes[0].params == {"camera_frame_id": "uav1/cam"}
    with pytest.raises(BringupError, match="prefix_frames must be true or false"):
        load(_yaml(tmp_path, "c.yaml", with_flag.replace("FLAG", "maybe")))


def _yaml(tmp_path: Path, name: str, text: str) -> Path:
    (tmp_path / name).write_text(textwrap.dedent(text).lstrip())
    return tmp_path / name
