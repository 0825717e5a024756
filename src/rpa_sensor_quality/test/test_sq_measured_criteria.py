"""Measured criteria sets (``cnn:<model>``, written by rpa_cnn's n50): found by name, loaded, served, and
refused with the reason."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rpa_sensor_quality.cli import main as sq_main
from rpa_sensor_quality.criteria import (
    CRITERIA_PATH_ENV,
    criteria_dirs,
    get_criteria,
    load_criteria_file,
    measured_names,
    resolve_criteria,
)
from rpa_sensor_quality.errors import SensorQualityError

DOC = """name: cnn:toy
kind: johnson
description: a measured set
thresholds: {detection: 1.3, recognition: 4.2}
provenance: {model: /m/model.onnx, data: /d, date: '2026-12-18T10:00:00Z'}
"""


def eq48(n, n50):
    x = np.asarray(n, float) / n50
    e = 2.7 + 0.7 * x
    return x**e / (1 + x**e)


@pytest.fixture
def crit_dir(tmp_path, monkeypatch):
    d = tmp_path / "criteria"
    d.mkdir()
    (d / "toy.yaml").write_text(DOC)
    monkeypatch.setenv(CRITERIA_PATH_ENV, str(d))
    return d


def test_found_by_name_with_provenance(crit_dir):
    c = get_criteria("cnn:toy")
    assert c.name == "cnn:toy" and c.kind == "johnson" and c.unit == "cycles"
    assert c.thresholds == {"detection": 1.3, "recognition": 4.2}
    assert c.provenance["model"] == "/m/model.onnx" and c.provenance["date"].startswith("2026")
    assert get_criteria("CNN:toy", ["recognition"]).tasks == ("recognition",)
    assert get_criteria("cnn:toy", ["recognition"]).provenance == c.provenance
    assert "cnn:toy" in measured_names()
    n = np.array([0.5, 2.0, 4.2, 9.0])
    np.testing.assert_allclose(c.probability("recognition", 0.01, 0.02 * n), eq48(0.02 * n / 0.02, 4.2), rtol=1e-12)
    # inverse: at the largest GSD for P >= 0.9, Eq 4.8 gives exactly 0.9
    g = c.max_gsd_m("recognition", 0.9, 0.05)
    assert eq48(0.05 / (2 * g), 4.2) == pytest.approx(0.9, abs=1e-12)


def test_search_order_and_default_folder(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (b / "toy.json").write_text(json.dumps({"name": "cnn:toy", "kind": "johnson", "thresholds": {"detection": 2.0}}))
    monkeypatch.setenv(CRITERIA_PATH_ENV, f"{a}:{b}")
    assert get_criteria("cnn:toy").thresholds == {"detection": 2.0}
    (a / "toy.yaml").write_text(DOC)
    assert get_criteria("cnn:toy").thresholds["detection"] == 1.3  # the first folder wins
    monkeypatch.delenv(CRITERIA_PATH_ENV)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert criteria_dirs() == [tmp_path / "xdg" / "rpa_vision" / "criteria"]
    with pytest.raises(SensorQualityError, match=r"no measured criteria 'cnn:toy'.*xdg/rpa_vision/criteria"):
        get_criteria("cnn:toy")


@pytest.mark.parametrize(("text", "match"), [
    ("name: cnn:other\nkind: johnson\nthresholds: {detection: 1}\n", "holds the set 'cnn:other', not 'cnn:toy'"),
    ("name: cnn:toy\nkind: johnson\nthresholds: {detection: 1}\nextra: 1\n", "unknown key"),
    ("name: cnn:toy\nkind: johnson\n", "missing 'thresholds'"),
    ("name: cnn:toy\nkind: johnson\nthresholds: {detection: -1}\n", "threshold of task 'detection'"),
    ("name: cnn:toy\nkind: magic\nthresholds: {detection: 1}\n", "criteria kind must be"),
    ("- a list\n", "expected a mapping"),
    ("name: [unclosed\n", "cannot parse it"),
])
def test_bad_files_are_refused_with_the_reason(crit_dir, text, match):
    (crit_dir / "toy.yaml").write_text(text)
    with pytest.raises(SensorQualityError, match=match):
        get_criteria("cnn:toy")


@pytest.mark.parametrize("name", ["cnn:../etc/passwd", "cnn:", "cnn:a/b", "cnn:" + "x" * 65, "cnn:.hidden"])
def test_names_cannot_reach_outside_the_folders(crit_dir, name):
    with pytest.raises(SensorQualityError, match="letters, digits"):
        get_criteria(name)


def test_a_file_path_only_through_resolve_criteria(crit_dir):
    path = str(crit_dir / "toy.yaml")
    assert resolve_criteria(path).name == "cnn:toy"
    assert load_criteria_file(path).thresholds["recognition"] == 4.2
    with pytest.raises(SensorQualityError, match="unknown criteria"):
        get_criteria(path)  # the node's lookup takes names only


def test_cli_envelope_and_gsd_with_a_measured_set(crit_dir, tmp_path, capsys):
    png = tmp_path / "e.png"
    rc = sq_main(["envelope", "--camera", "dji_mavic_2_pro", "--target", "least_sandpiper", "--criteria", "cnn:toy",
                  "--altitude-m", "1:40:20", "--ground-range-m", "0:30:10", "--plot", str(png), "--grid-rows", "0"])
    out = capsys.readouterr().out
    assert rc == 0 and png.is_file()
    assert "measured   model /m/model.onnx, data /d" in out
    rows = {tuple(line.split()[:2]): line for line in out.splitlines() if line.startswith(("cnn:toy", "thesis"))}
    assert set(rows) == {("cnn:toy", "detection"), ("cnn:toy", "recognition"), ("thesis", "detection"),
                         ("thesis", "recognition")}  # the human set beside it, the tasks both have
    # max altitude at nadir for P >= 0.5 is d_c / (2 N50 kavg), written out: kavg from the per-pixel angles
    hf = math.radians(77.0)
    vf = 2 * math.atan(math.tan(hf / 2) * 3648 / 5472)
    kavg = math.sqrt(2 * math.tan(hf / (2 * 5472)) * 2 * math.tan(vf / (2 * 3648)))
    h_max = math.sqrt(0.078 * 0.031) / (2 * 4.2 * kavg)
    assert float(rows[("cnn:toy", "recognition")].split()[5]) == pytest.approx(h_max, rel=1e-3)
    rc = sq_main(["gsd", "--camera", "dji_mavic_2_pro", "--altitude-m", "10", "--target", "least_sandpiper",
                  "--criteria", "cnn:toy", "--json"])
    d = json.loads(capsys.readouterr().out)[0]
    assert rc == 0 and d["criteria"] == "cnn:toy"
    assert d["tasks"][1]["probability"] == pytest.approx(float(eq48(d["cycles"], 4.2)), rel=1e-12)


@pytest.mark.parametrize(("argv", "match"), [
    (["--criteria", "cnn:missing"], "no measured criteria 'cnn:missing'"),
    (["--criteria", "cnn:toy", "--compare", "nope"], "unknown criteria 'nope'"),
    (["--criteria", "cnn:count"], "share no task"),
])
def test_cli_errors_are_one_line(crit_dir, capsys, argv, match):
    (crit_dir / "count.yaml").write_text("name: cnn:count\nkind: johnson\nthresholds: {counting: 2}\n")
    rc = sq_main(["envelope", "--camera", "dji_mavic_2_pro", "--target", "least_sandpiper", *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and match in err, err
