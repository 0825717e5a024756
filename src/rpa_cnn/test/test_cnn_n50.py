"""rpa_cnn.n50: a CNN's own N50 per task, and its criteria set served by rpa_sensor_quality.

- the fit's pieces against independent references: Wilson intervals (published values), the
  chi-square survival function (closed forms), the degradation (cv2 directly), the ML fit
  (recovers a known N50 from simulated trials);
- the sampling-theory test: classes are gratings of k and k+1 bar pairs across the target, so
  the classes can only be told apart once the target spans about k+1 cycles (Nyquist); a small
  CNN trained in the test must come out near that and move with k;
- the round trip: n50 -> criteria file -> rpa_sensor_quality (library, CLI with the plot and
  the inverse solve, and the real /sensor_quality/envelope and /point services) -> the
  probabilities are Eq 4.8 with the fitted N50, computed here independently;
- clear one-line errors: model/metadata mismatch, a set without sizes, a grid short of the
  model's input resolution.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from rpa_cnn import n50
from rpa_cnn.errors import CnnError
from rpa_cnn.n50_cli import main as n50_main

SOURCE_PX = 64  # the gratings fill the frame: d_c = 64 px
INPUT_PX = 32  # model input: full resolution at N = 16


def eq48(n, n50_value):
    """Thesis Eq 4.8 written out here (not rpa_sensor_quality's implementation)."""
    x = np.asarray(n, float) / n50_value
    e = 2.7 + 0.7 * x
    return x**e / (1 + x**e)


# ---- pieces ----------------------------------------------------------------------------
def test_wilson_matches_published_values():
    lo, hi = n50.wilson(8, 10)  # Wilson 1927 / Newcombe 1998 example: 8/10 -> 0.4902, 0.9433
    assert float(lo) == pytest.approx(0.4902, abs=1e-4) and float(hi) == pytest.approx(0.9433, abs=1e-4)
    lo, hi = n50.wilson(0, 20)  # 0/20 -> 0, 0.1611
    assert float(lo) == 0.0 and float(hi) == pytest.approx(0.1611, abs=1e-4)


@pytest.mark.parametrize("x", [0.01, 0.5, 3.84, 10.0, 40.0, 200.0])
def test_chi2_survival_matches_closed_forms(x):
    assert n50.chi2_sf(x, 2) == pytest.approx(math.exp(-x / 2), rel=1e-9, abs=1e-300)
    assert n50.chi2_sf(x, 1) == pytest.approx(math.erfc(math.sqrt(x / 2)), rel=1e-8, abs=1e-300)
    assert n50.chi2_sf(x, 4) == pytest.approx(math.exp(-x / 2) * (1 + x / 2), rel=1e-9, abs=1e-300)


def test_degrade_is_area_down_to_2n_pixels_then_up_to_the_input():
    import cv2

    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    out, n_eff = n50.degrade(img, 64.0, 4.0, (32, 32))
    ref = cv2.resize(cv2.resize(img, (8, 8), interpolation=cv2.INTER_AREA), (32, 32),
                     interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(out, ref)
    assert n_eff == 4.0
    # above the model's resolution the model sees d_c * 32/64 / 2 = 16 cycles, whatever was asked
    out, n_eff = n50.degrade(img, 64.0, 40.0, (32, 32))
    np.testing.assert_array_equal(out, cv2.resize(img, (32, 32), interpolation=cv2.INTER_AREA))
    assert n_eff == 16.0
    # a target of 20 px in a 100 x 50 image at 3 cycles: 6 px across -> 30 x 15 px, N stays 3
    out, n_eff = n50.degrade(rng.integers(0, 256, (50, 100), dtype=np.uint8), 20.0, 3.0, (32, 32))
    assert out.shape == (32, 32) and n_eff == pytest.approx(3.0)


def test_fit_recovers_a_known_n50_and_its_interval_covers_it():
    rng = np.random.default_rng(5)
    grid = np.geomspace(0.5, 16, 14)
    truth, chance = 3.7, 0.25
    n = np.tile(grid, (400, 1))
    y = rng.random(n.shape) < chance + (1 - chance) * eq48(n, truth)
    task = n50.Task("t", (("a",), ("b",), ("c",), ("d",)))
    tf = n50.fit(n50.TaskFit(task, grid, n, y), bootstrap=300)
    assert tf.n50 == pytest.approx(truth, rel=0.05) and tf.lapse < 0.01
    assert tf.ci[0] < truth < tf.ci[1] and tf.ci[1] - tf.ci[0] < 0.6
    assert tf.p_value > 0.001 and tf.df == 12  # the right model fits; 14 points - N50 - lapse
    fixed = n50.fit(n50.TaskFit(task, grid, n, y), bootstrap=0, lapse=0.0)  # a given lapse is not a parameter
    assert fixed.df == 13 and fixed.lapse == 0.0 and not fixed.lapse_fitted
    assert fixed.n50 == pytest.approx(truth, rel=0.05)
    # the same trials without the chance floor would be a different, worse model
    tf0 = n50.fit(n50.TaskFit(n50.Task("t", (("a",), ("b",))), grid, n, y), bootstrap=0)
    assert tf0.deviance > tf.deviance + 50


def _crossing_ref(n50_value, chance, lapse):
    """Where chance + (1 - chance - lapse) Eq 4.8 reaches chance + (1 - chance) / 2, by bisection here."""
    lo, hi = n50_value / 100, n50_value * 100
    level = chance + (1 - chance) / 2
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if chance + (1 - chance - lapse) * eq48(mid, n50_value) < level else (lo, mid)
    return math.sqrt(lo * hi)


# (N50 of Eq 4.8, alternatives, lapse): the case (2 classes, 2.5 %) and others
LAPSE_CURVES = [(10.0, 2, 0.025), (10.0, 2, 0.0), (6.0, 2, 0.08), (2.0, 3, 0.04), (4.0, 4, 0.06), (3.0, 2, 0.05),
                (15.0, 2, 0.03), (1.5, 2, 0.1)]


def _simulate(rng, n50_value, chance, lapse, images, grid):
    n = np.tile(grid, (images, 1))
    return n, rng.random(n.shape) < chance + (1 - chance - lapse) * eq48(n, n50_value)


def test_lapse_fit_serves_the_curves_50_percent_above_chance_point():
    """Issue 24's goal on synthetic curves of known N50, guess rate and lapse: the served N50 is within
    15 % of the curve's own 50 %-above-chance crossing (the true one, and a held-out measured one), and
    its bootstrap interval covers it; the fit without a lapse term misses by more and is rejected."""
    grid = np.geomspace(0.5, 40, 14)
    covered = 0
    for i, (truth, m, lapse) in enumerate(LAPSE_CURVES):
        chance = 1.0 / m
        rng = np.random.default_rng(100 + i)
        n, y = _simulate(rng, truth, chance, lapse, 300, grid)
        task = n50.Task("t", tuple((f"c{j}",) for j in range(m)))
        tf = n50.fit(n50.TaskFit(task, grid, n, y), bootstrap=200, seed=i)
        cross = _crossing_ref(truth, chance, lapse)
        held_n, held_y = _simulate(rng, truth, chance, lapse, 2000, np.geomspace(0.5, 40, 40))
        held = n50.measured_crossing(held_n.mean(0), held_y.mean(0), chance)
        assert abs(tf.n50 / cross - 1) < 0.15, (truth, m, lapse, tf.n50, cross)
        assert abs(tf.n50 / held - 1) < 0.15, (truth, m, lapse, tf.n50, held)
        assert tf.lapse == pytest.approx(lapse, abs=0.02)
        assert tf.n50_ttpf == pytest.approx(truth, rel=0.15)
        assert tf.p_value > 0.01 and not n50.judge([tf], n50.MIN_FIT_P)
        covered += tf.ci[0] <= cross <= tf.ci[1]
        if lapse >= 0.04:  # without the lapse term the fit pushes N50 up to reach P = 1, and the deviance says so
            old = n50.fit(n50.TaskFit(task, grid, n, y), bootstrap=0, lapse=0.0)
            assert old.n50 > 1.15 * cross and old.p_value < 0.01 and n50.judge([old], n50.MIN_FIT_P) == [old]
    assert covered >= len(LAPSE_CURVES) - 1  # 95 % intervals: at most one of eight may miss


def test_crossing_is_n50_without_lapse_and_above_it_with_one():
    assert float(n50.crossing(4.0, 0.5, 0.0)) == pytest.approx(4.0, rel=1e-9)
    for chance, lapse in ((0.5, 0.025), (0.25, 0.1), (1 / 3, 0.05)):
        c = float(n50.crossing(4.0, chance, lapse))
        assert c > 4.0 and c == pytest.approx(_crossing_ref(4.0, chance, lapse), rel=1e-6)
        assert float(n50.model_p(c, 4.0, chance, lapse)) == pytest.approx(chance + (1 - chance) / 2, abs=1e-9)


def test_grid_points_that_floor_to_the_same_input_are_counted_once():
    grid = np.array([0.25, 0.435, 1.0, 2.0, 16.0, 20.0])
    # two images: 0.25 and 0.435 both give 1 px (N 0.5), 16 and 20 are both at the model's resolution
    n = np.array([[0.5, 0.5, 1.0, 2.0, 16.0, 16.0], [0.5, 0.5, 1.0, 2.0, 16.0, 16.0]])
    y = np.array([[1, 1, 0, 1, 1, 1], [0, 0, 1, 1, 1, 1]], bool)
    tf = n50.dedupe_points(n50.TaskFit(n50.Task("t", (("a",), ("b",))), grid, n, y))
    assert tf.n_grid.tolist() == [0.25, 1.0, 2.0, 16.0] and tf.dropped_points == [0.435, 20.0]
    assert tf.n.shape == (2, 4) and tf.correct[:, 0].tolist() == [True, False]
    assert n50.fit(tf, bootstrap=0).df == 2  # 4 distinct points - N50 - lapse
    # an N that differs for one image only is a different point
    n2 = n.copy()
    n2[1, 1] = 0.6
    assert n50.dedupe_points(n50.TaskFit(n50.Task("t", (("a",), ("b",))), grid, n2, y)).dropped_points == [20.0]


def test_task_specs():
    classes = ["bird", "plane", "background"]
    t = n50.parse_task("detection:bird+plane|background", classes)
    assert t.alternatives == (("bird", "plane"), ("background",)) and t.chance == 0.5
    with pytest.raises(CnnError, match="not one of the model's classes"):
        n50.parse_task("detection:bird|dog", classes)
    with pytest.raises(CnnError, match="at least 2 alternatives"):
        n50.parse_task("detection:bird+plane", classes)
    with pytest.raises(CnnError, match="more than one alternative"):
        n50.parse_task("recognition:bird|bird", classes)


# ---- the grating models ----------------------------------------------------------------
def _grating_model(root: Path, k: int) -> tuple[Path, Path]:
    """Train the thesis CNN (small) on k vs k+1 cycle gratings; return (model folder, test set)."""
    import cv2

    from rpa_cnn.data import find_dataset
    from rpa_cnn.export import export
    from rpa_cnn.model import ModelConfig
    from rpa_cnn.synthetic import grating
    from rpa_cnn.train import TrainConfig, train

    rng = np.random.default_rng(k)
    for split, count in (("train", 300), ("test", 100)):
        for c in (k, k + 1):
            d = root / split / f"c{c}"
            d.mkdir(parents=True)
            for i in range(count):
                img = grating(c, rng, SOURCE_PX)
                if split == "train":  # trained on every resolution at which both gratings are resolved
                    nn = float(np.exp(rng.uniform(np.log(k + 1.5), np.log(16))))
                    img, _ = n50.degrade(img, SOURCE_PX, nn, (INPUT_PX, INPUT_PX))
                cv2.imwrite(str(d / f"{i:04d}.png"), img)
    res = train(ModelConfig(filters=16, dense=64, input_size=INPUT_PX),
                TrainConfig(epochs=6, batch_size=32, augment=False, seed=0), find_dataset(root / "train"),
                progress=False, log=None)
    assert res.final.val_acc > 0.95, res.final
    export(res.model, res.classes, res.model_config, root / "model", metrics=res.metrics(),
           normalisation=res.normalisation)
    return root / "model", root / "test"


@pytest.fixture(scope="module")
def gratings(tmp_path_factory):
    return {k: _grating_model(tmp_path_factory.mktemp(f"grating{k}"), k) for k in (2, 5)}


@pytest.fixture(scope="module")
def measured(gratings, tmp_path_factory):
    """n50 run through its CLI on both models: {k: report}; the k=2 set is installed in a criteria folder."""
    crit_dir = tmp_path_factory.mktemp("criteria")
    out = {}
    mp = pytest.MonkeyPatch()
    mp.setenv("RPA_CRITERIA_PATH", str(crit_dir))
    try:
        for k, (model, test) in gratings.items():
            d = tmp_path_factory.mktemp(f"n50_{k}")
            rc = n50_main([str(model / "model.onnx"), str(test), "--name", f"grating{k}", "--critical-px",
                           str(SOURCE_PX), "--n-points", "24", "--out", str(d), "--no-progress", "--seed", "1",
                           "--min-fit-p", "0", *(["--install"] if k == 2 else [])])
            assert rc == 0
            out[k] = json.loads((d / "n50_report.json").read_text())
            out[k]["dir"] = d
    finally:
        mp.undo()
    return out, crit_dir


def test_grating_n50_near_the_sampling_limit_and_moves_with_k(measured):
    reports, _ = measured
    n50s = {}
    for k, r in reports.items():
        (t,) = r["tasks"]
        nyquist = k + 1  # the (k+1)-cycle grating is resolved from 2(k+1) pixels across the target
        assert t["chance"] == 0.5 and t["task"] == "recognition"
        assert 0.6 * nyquist <= t["n50"] <= 1.25 * nyquist, (k, t["n50"])
        assert t["ci95"][0] <= t["n50"] <= t["ci95"][1]
        pts = t["points"]
        assert pts[0]["p"] < 0.65 and pts[-1]["p"] > 0.95  # chance when unresolved, right when resolved
        # a perfect model at full resolution: no lapse. Below the limit a grating aliases (P dips back to
        # chance between 1.5 and 2.5 cycles for k = 2), which no Eq 4.8 curve follows: the deviance says so, and
        # the fixture serves it only because it passes --min-fit-p 0
        assert t["lapse"] < 0.01 and t["served"] and not t["rejected"]
        assert t["p_value"] < 0.01
        n50s[k] = t["n50"]
    assert 1.5 <= n50s[5] - n50s[2] <= 4.5, n50s  # theory: 3 cycles apart
    assert reports[2]["tasks"][0]["ci95"][1] < reports[5]["tasks"][0]["ci95"][0]


def test_outputs_criteria_file_report_and_plot(measured):
    reports, crit_dir = measured
    from rpa_sensor_quality.criteria import load_criteria_file

    d = reports[2]["dir"]
    crit = load_criteria_file(d / "grating2.yaml")
    assert crit.name == "cnn:grating2" and crit.kind == "johnson"
    assert crit.thresholds["recognition"] == pytest.approx(reports[2]["tasks"][0]["n50"], rel=1e-5)
    for key in ("model", "model_sha256", "data", "date"):
        assert crit.provenance[key]
    assert crit.provenance["model"].endswith("model.onnx") and "test" in crit.provenance["data"]
    assert "forced choice" in reports[2]["forced_choice_correction"]
    # the fit's record: lapse, full-precision p_value, duplicate grid points dropped (N 0.25 .. 0.75 all give 1 px)
    t = reports[2]["tasks"][0]
    fit_prov = crit.provenance["fit"]["recognition"]
    assert fit_prov["p_value"] == t["p_value"] and fit_prov["deviance"] == t["deviance"]
    assert fit_prov["lapse_fitted"] and 0.0 <= fit_prov["lapse"] <= 0.2 and fit_prov["served"]
    assert t["dropped_grid_points"] and min(t["dropped_grid_points"]) < 0.75
    assert len(t["points"]) + len(t["dropped_grid_points"]) == 24 and t["df"] == len(t["points"]) - 2
    assert len({p["n_mean"] for p in t["points"]}) == len(t["points"])
    assert (crit_dir / "grating2.yaml").is_file() and not (crit_dir / "grating5.yaml").exists()
    png = (d / "n50.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


# ---- serving ---------------------------------------------------------------------------
MAVIC = dict(width=5472, height=3648, hfov=77.0)
BIRD_DC = math.sqrt(0.078 * 0.031)


def _gsd_avg_nadir(h):
    """GSD_avg at nadir, thesis Eqs 4.2-4.4 and 4.6 written out here: per-pixel angle, GSD = 2 R tan(IFOV / 2)."""
    hfov = math.radians(MAVIC["hfov"])
    vfov = 2 * math.atan(math.tan(hfov / 2) * MAVIC["height"] / MAVIC["width"])
    gh = 2 * h * math.tan(hfov / (2 * MAVIC["width"]))
    gv = 2 * h * math.tan(vfov / (2 * MAVIC["height"]))
    return math.sqrt(gh * gv)


def test_library_and_cli_serve_the_fitted_n50(measured, monkeypatch, tmp_path, capsys):
    reports, crit_dir = measured
    monkeypatch.setenv("RPA_CRITERIA_PATH", str(crit_dir))
    from rpa_sensor_quality.cli import main as sq_main
    from rpa_sensor_quality.criteria import TARGETS, get_criteria
    from rpa_sensor_quality.envelope import envelope
    from rpa_sensor_quality.optics import Camera

    fitted = reports[2]["tasks"][0]["n50"]
    crit = get_criteria("cnn:grating2")
    alt = np.linspace(1, 60, 12)
    env = envelope(Camera(5472, 3648, 77.0), TARGETS["least_sandpiper"], crit, alt, [0.0], 0.8)
    ref = [eq48(BIRD_DC / (2 * _gsd_avg_nadir(h)), fitted) for h in alt]
    np.testing.assert_allclose(env.probability[0, :, 0], ref, rtol=1e-6)
    # the inverse solve: P(h_max) = 0.8 exactly, by Eq 4.8 with the fitted N50
    h_max = env.limits[0].max_altitude_m
    assert eq48(BIRD_DC / (2 * _gsd_avg_nadir(h_max)), fitted) == pytest.approx(0.8, abs=1e-9)
    # CLI: envelope with the plot beside the human (thesis) one, JSON
    png = tmp_path / "env.png"
    rc = sq_main(["envelope", "--camera", "dji_mavic_2_pro", "--target", "least_sandpiper", "--criteria",
                  "cnn:grating2", "--altitude-m", "1:60:30", "--ground-range-m", "0:40:20", "--plot", str(png),
                  "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["criteria"] == "cnn:grating2" and d["compare"]["criteria"] == "thesis"
    assert d["compare"]["tasks"][0]["task"] == "recognition" and d["compare"]["tasks"][0]["threshold"] == 3.0
    assert d["tasks"][0]["threshold"] == pytest.approx(fitted)
    assert d["criteria_provenance"]["model_sha256"]
    import matplotlib.image

    h, w = matplotlib.image.imread(png).shape[:2]
    assert w > 1.6 * h  # one task, two panels side by side: CNN and human
    # a criteria file path works in the CLI too, and the table names the measured model
    rc = sq_main(["envelope", "--camera", "dji_mavic_2_pro", "--target", "least_sandpiper", "--criteria",
                  str(crit_dir / "grating2.yaml"), "--grid-rows", "0"])
    text = capsys.readouterr().out
    assert rc == 0 and "measured   model" in text and "thesis" in text


@pytest.mark.ros
def test_envelope_and_point_services_use_the_fitted_n50(measured):
    from rpa_common.testing import call_service, node_process, ros_context

    from rpa_interfaces.srv import SensorQualityEnvelope, SensorQualityPoint

    reports, crit_dir = measured
    fitted = reports[2]["tasks"][0]["n50"]
    with node_process("rpa_sensor_quality", "sensor_quality_node", env={"RPA_CRITERIA_PATH": str(crit_dir)}) as proc, \
            ros_context("n50_client") as node:
        env_c = node.create_client(SensorQualityEnvelope, "/sensor_quality/envelope")
        pt_c = node.create_client(SensorQualityPoint, "/sensor_quality/point")
        assert env_c.wait_for_service(timeout_sec=30.0) and pt_c.wait_for_service(timeout_sec=30.0), \
            "".join(proc.output_lines)

        req = SensorQualityEnvelope.Request(
            camera_id="dji_mavic_2_pro", target_height_m=0.078, target_width_m=0.031, altitude_min_m=1.0,
            altitude_max_m=60.0, altitude_steps=12, ground_range_min_m=0.0, ground_range_max_m=0.0,
            ground_range_steps=1, required_probability=0.8, criteria="cnn:grating2")
        res = call_service(env_c, req)
        assert res.success, res.message
        assert list(res.tasks) == ["recognition"] and res.task_thresholds[0] == pytest.approx(fitted)
        prob = np.frombuffer(res.probability, dtype=np.float32)
        ref = [eq48(BIRD_DC / (2 * _gsd_avg_nadir(h)), fitted) for h in res.altitude_m]
        np.testing.assert_allclose(prob, ref, atol=2e-7)
        assert eq48(BIRD_DC / (2 * _gsd_avg_nadir(res.max_altitude_m[0])), fitted) == pytest.approx(0.8, abs=1e-9)
        res = call_service(pt_c, SensorQualityPoint.Request(camera_id="dji_mavic_2_pro", target_height_m=0.078,
                                                            target_width_m=0.031, altitude_m=10.0,
                                                            criteria="cnn:grating2"))
        assert res.success, res.message
        assert res.probability[0] == pytest.approx(eq48(BIRD_DC / (2 * _gsd_avg_nadir(10.0)), fitted), rel=1e-9)
        # a set that is not there: success=false with the reason, and the node keeps serving
        res = call_service(pt_c, SensorQualityPoint.Request(camera_id="dji_mavic_2_pro", target_height_m=0.078,
                                                            target_width_m=0.031, altitude_m=10.0, criteria="cnn:nope"))
        assert not res.success and "no measured criteria 'cnn:nope'" in res.message
        res = call_service(pt_c, SensorQualityPoint.Request(camera_id="dji_mavic_2_pro", target_height_m=0.078,
                                                            target_width_m=0.031, altitude_m=10.0,
                                                            criteria="cnn:../../etc/passwd"))
        assert not res.success and "letters, digits" in res.message
        assert proc.poll() is None


def test_undecodable_images_are_skipped_and_counted(gratings, tmp_path, capsys):
    _, test = gratings[2]
    data = tmp_path / "set"
    shutil.copytree(test, data)
    (data / "c2" / "broken.png").write_bytes(b"not a png")
    out = tmp_path / "out"
    assert n50_main([str(gratings[2][0] / "model.onnx"), str(data), "--name", "skip", "--critical-px",
                     str(SOURCE_PX), "--n-points", "8", "--bootstrap", "20", "--out", str(out), "--no-progress",
                     "--min-fit-p", "0"]) == 0
    err = capsys.readouterr().err
    assert "1 undecodable image(s) skipped" in err and "broken.png" in err
    r = json.loads((out / "n50_report.json").read_text())
    assert r["provenance"]["skipped_images"] == 1 and r["provenance"]["images"] == 200


def test_a_fit_the_deviance_rejects_is_not_served(gratings, tmp_path, capsys):
    """The k = 2 grating aliases below its sampling limit (P back at chance near 2.5 cycles), which no
    Eq 4.8 curve follows: the deviance rejects the fit, and n50 serves nothing unless told to."""
    import yaml

    model, test = gratings[2]
    out = tmp_path / "out"
    argv = [str(model / "model.onnx"), str(test), "--name", "bad", "--critical-px", str(SOURCE_PX), "--n-points",
            "10", "--bootstrap", "20", "--out", str(out), "--no-progress"]
    _one_line_error(capsys, argv, "no criteria written: the deviance rejects every fit")
    assert not (out / "bad.yaml").exists()
    (t,) = json.loads((out / "n50_report.json").read_text())["tasks"]
    assert t["rejected"] and not t["served"] and t["p_value"] < 0.01
    # --min-fit-p 0 serves it anyway; the YAML keeps the tiny p value in full precision; a given lapse is held
    assert n50_main([*argv, "--min-fit-p", "0", "--lapse", "0.02"]) == 0
    doc = yaml.safe_load((out / "bad.yaml").read_text())
    (t,) = json.loads((out / "n50_report.json").read_text())["tasks"]
    assert 0.0 < doc["provenance"]["fit"]["recognition"]["p_value"] == t["p_value"] < 1e-6
    assert doc["thresholds"]["recognition"] == t["n50"]
    assert t["lapse"] == 0.02 and not t["lapse_fitted"] and t["df"] == len(t["points"]) - 1
    _one_line_error(capsys, [*argv, "--lapse", "often"], "--lapse must be 'fit' or a rate")
    _one_line_error(capsys, [*argv, "--min-fit-p", "1.5"], "--min-fit-p must be in [0, 1)")


# ---- clear errors ----------------------------------------------------------------------
def _one_line_error(capsys, argv, match):
    rc = n50_main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and err.startswith("n50: error: "), err
    assert match in err, err
    return err


def test_model_metadata_mismatch(gratings, tmp_path, capsys):
    model, test = gratings[2]
    bad = tmp_path / "model"
    shutil.copytree(model, bad)
    meta = json.loads((bad / "model.json").read_text())
    meta["classes"] = ["c2", "c3", "c4"]  # the network has 2 outputs
    (bad / "model.json").write_text(json.dumps(meta))
    _one_line_error(capsys, [str(bad / "model.onnx"), str(test), "--name", "x", "--critical-px", "64",
                             "--out", str(tmp_path / "o")], "gives 2 outputs but the metadata lists 3 classes")
    other = tmp_path / "other"
    shutil.copytree(test, other)
    (other / "c3").rename(other / "c9")  # a class the model does not know
    _one_line_error(capsys, [str(model / "model.onnx"), str(other), "--name", "x", "--critical-px", "64",
                             "--out", str(tmp_path / "o")], "model/metadata mismatch: the set's class(es) c9")
    assert not (tmp_path / "o").exists()  # nothing written


def test_set_without_sizes(gratings, tmp_path, capsys):
    model, test = gratings[2]
    _one_line_error(capsys, [str(model), str(test), "--name", "x", "--out", str(tmp_path / "o")],
                    "has no target sizes")
    sizes = tmp_path / "sizes.csv"
    sizes.write_text("path,w,h\nc2/0000.png,64,64\n")
    _one_line_error(capsys, [str(model), str(test), "--name", "x", "--sizes", str(sizes), "--out",
                             str(tmp_path / "o")], "image(s) have no size, e.g. c2/0001.png")


def test_grid_that_never_reaches_the_input_resolution(gratings, tmp_path, capsys):
    model, test = gratings[2]
    _one_line_error(capsys, [str(model), str(test), "--name", "x", "--critical-px", "64", "--n-max", "8",
                             "--out", str(tmp_path / "o")],
                    "never reaches the model's input resolution (32x32)")
    _one_line_error(capsys, [str(model), str(test), "--name", "../x", "--critical-px", "64"], "--name")


def test_sizes_from_bounding_boxes(gratings, tmp_path):
    """Per-image sizes (w, h of a box, d_c = sqrt(w h)) give the same result as the declared size."""
    _, test = gratings[2]
    rows = ["path,w,h"] + [f"{p.relative_to(test).as_posix()},128,32" for p in sorted(test.rglob("*.png"))]
    (tmp_path / "sizes.csv").write_text("\n".join(rows) + "\n")  # sqrt(128 * 32) = 64
    a = n50.load_set(test, sizes=tmp_path / "sizes.csv")
    b = n50.load_set(test, critical_px=64.0)
    assert [(i.path, i.label) for i in a] == [(i.path, i.label) for i in b]
    assert all(i.critical_px == pytest.approx(64.0) for i in a)


class _Biased:
    """A classifier that ignores its input and always answers ``answer`` (a guesser with a bias)."""

    classes = ("bars2", "bars3", "checks2", "empty")
    channels, input_size = 3, (32, 32)

    def __init__(self, answer: str) -> None:
        self.p = np.eye(len(self.classes))[self.classes.index(answer)]

    def preprocess(self, image):
        assert image.shape[:2] == self.input_size  # degrade() delivers the model's input size
        return image.transpose(2, 0, 1).astype(np.float32)

    def probabilities(self, batch):
        return np.tile(self.p, (len(batch), 1))


def test_balanced_alternatives_keep_any_guess_at_chance(tmp_path):
    """3 target classes vs 1 background, unequal counts: a biased guesser still scores exactly 1/m."""
    import cv2

    for name, count in (("bars2", 7), ("bars3", 5), ("checks2", 6), ("empty", 4)):
        (tmp_path / name).mkdir()
        for i in range(count):
            cv2.imwrite(str(tmp_path / name / f"{i}.png"), np.full((40, 40, 3), 100, np.uint8))
    items = n50.load_set(tmp_path, critical_px=40.0)
    classes = list(_Biased.classes)
    tasks = [n50.parse_task("detection:bars2+bars3+checks2|empty", classes),
             n50.parse_task("identification:bars2|bars3", classes),
             n50.parse_task("recognition:bars2+bars3|checks2|empty", classes)]
    grid = n50.n_grid(0.5, 10.0, 5)
    for answer in ("empty", "bars3"):
        fits = n50.measure(_Biased(answer), items, tasks, grid, progress=False, seed=3)
        for f in fits:
            per_alt = {"detection": 4, "identification": 5, "recognition": 4}[f.task.name]
            assert f.correct.shape == (per_alt * len(f.task.alternatives), 5)
            np.testing.assert_allclose(f.correct.mean(0), f.task.chance)  # 1/2, 1/2, 1/3
    assert [t.chance for t in tasks] == [0.5, 0.5, pytest.approx(1 / 3)]
