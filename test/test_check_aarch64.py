"""./rpa check-aarch64 (tools/check_aarch64_wheels.py) leaves nothing behind: its downloads go to a temporary
folder that is removed at the end, unless --dest names one to keep. pip is replaced by a stand-in that
"downloads" a wheel file, so no package index is needed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import check_aarch64_wheels as tool  # noqa: E402


@pytest.fixture
def fake_pip(monkeypatch):
    made: list[Path] = []

    def run(cmd, **kw):
        where = Path(cmd[cmd.index("-d") + 1])
        name, version = cmd[-1].split("==")
        wheel = where / f"{name}-{version}-py3-none-manylinux_2_28_aarch64.whl"
        wheel.write_bytes(b"x" * 1000)
        made.append(wheel)
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(tool.subprocess, "run", run)
    monkeypatch.setattr(tool, "non_ros_pins", lambda: [("numpy", "2.4.6"), ("opencv-python-headless", "5.1.0")])
    return made


def test_downloads_are_removed_at_the_end(fake_pip, tmp_path):
    out = tmp_path / "wheels.json"
    assert tool.main(["--also", "--out", str(out)]) == 0
    assert len(fake_pip) == 2 and all(w.name.endswith("aarch64.whl") for w in fake_pip)
    assert not any(w.exists() for w in fake_pip)
    assert not fake_pip[0].parent.parent.exists(), "the temporary download folder was left behind"
    assert "numpy" in out.read_text()


def test_dest_keeps_them(fake_pip, tmp_path):
    assert tool.main(["--also", "--dest", str(tmp_path / "keep"), "--out", str(tmp_path / "w.json")]) == 0
    assert all(w.exists() and w.parent.parent == tmp_path / "keep" for w in fake_pip)
