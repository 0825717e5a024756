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
  reason='reason not given', **kwargs)``; ``launch/launch_description.py``:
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


class LaunchConfiguration(_Recorded):
    def __init__(self, variable_name, *, default=None):
        self.variable_name, self.default = variable_name, default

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
        "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument, "Shutdown": Shutdown},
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


def split(ld: LaunchDescription) -> tuple[dict[str, DeclareLaunchArgument], list[dict]]:
    args = {e.name: e for e in ld.entities if isinstance(e, DeclareLaunchArgument)}
    nodes = [e.kw for e in ld.entities if isinstance(e, Node)]
    assert len(args) + len(nodes) == len(ld.entities), ld.entities
    return args, nodes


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
        assert node["namespace"] == LaunchConfiguration("namespace")
        files = [str(resolve_package_url(proc["params_file"]))] if proc.get("params_file") else []
        assert node["parameters"] == files + ([proc["params"]] if proc.get("params") else [])
        for f in files:
            assert Path(f).is_file(), f
        assert node["remappings"] == list((proc.get("remaps") or {}).items())
        assert node["arguments"] == [str(a) for a in proc.get("args") or []]
        assert node["ros_arguments"] is None
        assert node["respawn"] is bool(proc.get("respawn", False))
        if node["respawn"]:
            assert node["respawn_delay"] == RESPAWN_DELAY_S and "on_exit" not in node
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
