"""camera_node's source registry (issue 25): a package registers a source in the ament index, camera_node opens
it by name and declares its parameters, and a name nobody registered (``sim`` on the aircraft, where rpa_sim is
not installed) is one clear error naming the registered ones. The registrations here are made in temporary
ament prefixes, with a source class of this test's own, so nothing of rpa_sim is needed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rpa_camera import camera_node
from rpa_camera.camera_sources import SourceConfig, open_source, registered_sources, source_kind
from rpa_camera.camera_sources.registry import RESOURCE_TYPE, load_source, parse_resource
from rpa_camera.errors import CameraSourceError

PLUGIN = '''
import numpy as np
from rpa_common.params import Param
from rpa_camera.camera_sources.base import CameraSource


class GreySource(CameraSource):
    kind = "grey"
    PARAMETERS = (Param("grey_level", 7, "grey level", 0, 255), Param("shared_knob", 1.5, "shared", 0.0, 9.0))

    def __init__(self, fps=30.0, output=None, on_event=None, *, level=7, shared_knob=1.5):
        super().__init__(output, on_event)
        self.level, self.shared_knob = level, shared_knob

    def next_frame(self, timeout_s=1.0):
        return self._emit(np.full((4, 6), self.level, np.uint8), 1000)
'''


def _prefix(root: Path, package: str, text: str) -> Path:
    d = root / package / "share" / "ament_index" / "resource_index" / RESOURCE_TYPE
    d.mkdir(parents=True)
    (d / package).write_text(text)
    return root / package


@pytest.fixture
def grey_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A module ``grey_camera_plugin`` on sys.path and the ament index holding only its registration."""
    (tmp_path / "grey_camera_plugin.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    prefix = _prefix(tmp_path, "grey_pkg", "# a comment line\ngrey = grey_camera_plugin:GreySource\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    return prefix


def test_a_registered_source_opens_by_name_with_its_options(grey_plugin: Path) -> None:
    reg = registered_sources()
    assert list(reg) == ["grey"] and reg["grey"].package == "grey_pkg"
    assert source_kind("grey") == source_kind("GREY") == "grey"
    with open_source(SourceConfig("grey", width=3, height=2, encoding="mono8", options={"level": 200})) as src:
        f = src.next_frame()
    assert type(src).__name__ == "GreySource" and f.image.shape == (2, 3) and int(f.image[0, 0]) == 200


def test_camera_node_declares_a_registered_sources_parameters(grey_plugin: Path) -> None:
    sources = camera_node.loadable_sources()
    assert list(sources) == ["grey"]
    spec = camera_node.parameters(sources)
    assert "grey_level" in spec and "shared_knob" in spec and "source" in spec
    assert "sim_trajectory" not in spec  # only what is registered
    assert camera_node.parameters({}).params.keys() == {p.name for p in camera_node.BASE_PARAMETERS}
    values = {"grey_level": 9, "shared_knob": 2.0, "fps": 30.0}
    # <kind>_* without the prefix, the others as they are
    assert camera_node.source_options("grey", sources["grey"], values) == {"level": 9, "shared_knob": 2.0}


def test_sim_where_nobody_registered_it_is_one_clear_error(grey_plugin: Path) -> None:
    with pytest.raises(CameraSourceError) as e:
        source_kind("sim")
    assert str(e.value) == ("camera source 'sim' is not installed: no package registers it (registered: grey; "
                            "the simulated camera comes with rpa_sim)")
    with pytest.raises(CameraSourceError, match=r"not a registered source \(registered: grey\)"):
        source_kind("webcam")


def test_no_registration_at_all(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    assert registered_sources() == {}
    with pytest.raises(CameraSourceError, match=r"no package registers it \(none is registered;"):
        open_source(SourceConfig("sim"))
    assert source_kind(str(tmp_path)) == "folder"  # the built-in kinds need no registry


def test_bad_registrations_say_which_package_and_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(CameraSourceError, match=r"rpa_camera__camera_sources/pkg line 2: expected 'name = module:"):
        parse_resource("pkg", "ok = a.b:C\nno_colon = a.b\n")
    with pytest.raises(CameraSourceError, match="line 1"):
        parse_resource("pkg", "not an identifier = a:B\n")
    a = _prefix(tmp_path, "pkg_a", "cam = mod_a:Cam\n")
    b = _prefix(tmp_path, "pkg_b", "cam = mod_b:Cam\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{a}{os.pathsep}{b}")
    with pytest.raises(CameraSourceError, match=r"'cam' is registered twice: by pkg_a \(mod_a:Cam\) and by pkg_b"):
        registered_sources()
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(a))
    with pytest.raises(CameraSourceError, match=r"camera source 'cam' \(registered by pkg_a as mod_a:Cam\) cannot be "
                                                r"loaded: No module named 'mod_a'"):
        load_source(registered_sources()["cam"])
    assert camera_node.loadable_sources() == {}  # a broken registration declares nothing (said when chosen)


@pytest.mark.ros
def test_camera_node_without_rpa_sim_refuses_source_sim_in_one_line(tmp_path: Path) -> None:
    """The aircraft's install: every package of the workspace but rpa_sim. camera_node starts with another
    source, and source:=sim (its default) exits 2 with one line."""
    from rpa_common.testing import resolve

    paths = os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)
    env = {**os.environ, "AMENT_PREFIX_PATH": os.pathsep.join(p for p in paths if Path(p).name != "rpa_sim")}
    exe = resolve("rpa_camera", "camera_node")
    r = subprocess.run([sys.executable, exe, "--ros-args", "-p", "source:=sim"], env=env, capture_output=True,
                       text=True, timeout=60)
    lines = [line for line in (r.stdout + r.stderr).splitlines() if line.strip()]
    assert r.returncode == 2 and len(lines) == 1, lines
    assert lines[0].startswith("camera_node: error: camera source 'sim' is not installed: no package registers it")
    help_text = subprocess.run([sys.executable, exe, "--help"], env=env, capture_output=True, text=True,
                               timeout=60).stdout
    assert "fps" in help_text and "sim_trajectory" not in help_text  # the sim's parameters come with rpa_sim
    with_sim = subprocess.run([sys.executable, exe, "--help"], capture_output=True, text=True, timeout=60).stdout
    assert "sim_trajectory" in with_sim

