"""The Python bindings against the CLI on the same scan, and their handle rules."""
import json
import math
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

import fitmat

ROOT = Path(__file__).resolve().parents[3]
CLI = os.environ.get("FITMAT_CLI") or str(ROOT / "build" / "tools" / "fitmat")


def run(*args):
    return subprocess.run([CLI, *map(str, args)], check=True, capture_output=True, text=True)


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    d = tmp_path_factory.mktemp("scan") / "kapton"
    run("synth", d, "--material", "kapton", "--steps", "30", "--subrays", "4", "--seed", "3")
    return d


def test_version():
    major, minor, patch = (int(x) for x in fitmat.version().split("."))
    assert (major, minor, patch) >= (0, 1, 0)


def test_grids_equal_the_cli_json(scan, tmp_path):
    out = tmp_path / "g.json"
    run("grids", scan, "--grid", "8", "--json", out, "--quiet")
    j = json.loads(out.read_text())
    g = fitmat.Dataset(scan).grids(8)
    assert g["power"].shape == (30, 8, 8)
    assert g["step_limit"] == j["step_limit"]
    for k, step in enumerate(j["steps"]):
        for key in ("power", "theta_deg", "hits", "missing_fraction"):
            ref = np.array([[math.nan if x is None else x for x in row] for row in step[key]], dtype=float)
            np.testing.assert_array_equal(g[key][k].astype(float), ref, err_msg=f"{key}, step {k}")


def test_dataset_from_memory_equals_the_folder(scan):
    exp = json.loads((scan / "experiment.json").read_text())
    clouds = []
    for s in exp["steps"]:
        raw = (scan / s["cloud"]).read_bytes()
        body = raw[raw.index(b"end_header\n") + 11:]
        rec = np.frombuffer(body, dtype=np.dtype([("xyz", "<f4", 3), ("d", "<u2")]))
        clouds.append(np.column_stack([rec["xyz"], rec["d"].astype(np.float32)]))
    a, b = fitmat.Dataset(scan).grids(6), fitmat.Dataset.from_memory(exp, clouds).grids(6)
    np.testing.assert_array_equal(a["power"], b["power"])
    np.testing.assert_array_equal(a["hits"], b["hits"])


def test_fit_agrees_with_the_cli(scan, tmp_path):
    run("fit", scan, "--out", tmp_path / "cli", "--grid", "4", "--folds", "0", "--no-correct")
    cli = json.loads((tmp_path / "cli" / "fit.json").read_text())
    with fitmat.Dataset(scan) as ds:
        material, report = fitmat.fit(ds, grid=4, folds=0)
    assert report["base"] == cli["base"]
    assert report["metrics"] == cli["metrics"]
    # The typed views read the same document.
    assert report.base.family == cli["base"]["family"] and report.base.value == pytest.approx(cli["base"]["value"])
    assert report.in_sample.mre == pytest.approx(cli["metrics"]["in_sample"]["mre"])
    assert report.reproduces == cli["reproduction"]["reproduces"]
    material.save(tmp_path / "py")
    assert (tmp_path / "py" / "material.json").exists()
    assert "df::measured_factor" in material.mdl()
    back = fitmat.Material.load(tmp_path / "cli")
    u = np.linspace(0.05, 0.95, 10)
    p1, d1 = material.evaluate(u, u, 20.0, 1.0)
    p2, d2 = back.evaluate(u, u, 20.0, 1.0)
    np.testing.assert_allclose(p1, p2, rtol=1e-6)
    assert p1.shape == (10,)
    # Radiometry: P ~ 1 / R^2.
    p4, _ = material.evaluate(u, u, 20.0, 2.0)
    np.testing.assert_allclose(p4 * 4, p1, rtol=1e-5)


def test_simulate_and_diagnose(scan, tmp_path):
    run("fit", scan, "--out", tmp_path / "m", "--grid", "4", "--folds", "0", "--no-correct")
    m = fitmat.Material.load(tmp_path / "m")
    ds = fitmat.simulate(m, scan / "experiment.json", tmp_path / "sim")
    assert ds.steps == 30
    d = fitmat.diagnose(fitmat.Dataset(scan), grid=8, effects=["saturation"])
    assert d["grid"] == 8
    assert {c["effect"] for c in d["candidates"]} <= {"saturation"}
    # The package's diagnosis is the CLI's on the same scan; synth clips nothing below its
    # max_digits, so no ceiling is named.
    run("diagnose", scan, "--grid", "8", "--effects", "saturation", "--json", tmp_path / "d.json")
    cli = json.loads((tmp_path / "d.json").read_text())
    assert [f["effect"] for f in d["findings"]] == [f["effect"] for f in cli["findings"]]
    assert d["baseline"]["family"] == cli["baseline"]["family"]
    assert d["baseline"]["rmse"] == pytest.approx(cli["baseline"]["rmse"], rel=1e-6)
    assert "saturation" not in {f["effect"] for f in d["findings"]}
    assert [f.effect for f in d.findings] == [f["effect"] for f in d["findings"]]
    assert d.baseline_family == cli["baseline"]["family"] and d.named("saturation") is None

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fitmat import plot

    axes = plot.residuals(d)
    assert len(axes) == len(d["covariate_tests"]["tests"]) == 8
    for ax, t in zip(axes, d["covariate_tests"]["tests"]):
        line = ax.get_lines()[-1]
        assert np.allclose(line.get_ydata(), [100 * b["mean_relative_residual"] for b in t["bins"]])
        assert ax.get_xlabel().startswith(t["covariate"])
    one = plot.residuals(d, ["time_s"])
    assert len(one) == 1 and one[0].get_xlabel().startswith("time_s")
    with pytest.raises(ValueError, match="no covariate test for nope"):
        plot.residuals(d, ["nope"])
    plt.savefig(tmp_path / "r.png")
    assert (tmp_path / "r.png").stat().st_size > 1000


def test_compare_and_threshold_agree_with_the_cli(scan, tmp_path):
    run("fit", scan, "--out", tmp_path / "m", "--grid", "4", "--folds", "0", "--no-correct")
    run("simulate", "--material", tmp_path / "m", "--experiment", scan / "experiment.json", "--out", tmp_path / "cli",
        "--compare", scan, "--json", tmp_path / "cmp.json")
    cli = json.loads((tmp_path / "cmp.json").read_text())
    m = fitmat.Material.load(tmp_path / "m")
    assert m.name == "kapton" and fitmat.Dataset(scan).material == "kapton"
    sim = fitmat.simulate(m, scan / "experiment.json", tmp_path / "py")
    py = fitmat.compare(m, fitmat.Dataset(scan), sim)
    for key in ("grid", "step_limit", "mre", "rmse_w", "mae_w", "corrections"):
        assert py[key] == cli[key], key
    # A threshold above every reading leaves no return in any step: the scan is refused.
    with pytest.raises(fitmat.BadInputError, match="no step has any point in the ROI") as e:
        fitmat.simulate(m, scan / "experiment.json", tmp_path / "none", threshold_digits=1e9)
    assert e.value.status is fitmat.Status.BAD_INPUT
    with pytest.raises(fitmat.BadInputError, match=re.escape(str(tmp_path / "cmp.json"))):
        fitmat.simulate(m, tmp_path / "cmp.json", tmp_path / "bad")  # not an experiment: named by its path
    assert {"saturation", "specular_lobe"} <= {e["name"] for e in fitmat.effects()}


def test_progress_stops_a_fit(scan, tmp_path):
    seen = []

    def progress(stage, fraction):
        seen.append(stage)
        return len(seen) < 2

    ctx = fitmat.Context("cpu", progress=progress)
    with pytest.raises(fitmat.Cancelled) as e:
        fitmat.fit(fitmat.Dataset(scan, ctx), grid=2, folds=0)
    assert e.value.status is fitmat.Status.CANCELLED and e.value.status == -8
    assert len(seen) == 2 and seen[0] == "radiometric scale"

    def raises(stage, fraction):
        raise KeyError(stage)

    with pytest.raises(KeyError, match="radiometric scale"):
        fitmat.fit(fitmat.Dataset(scan, fitmat.Context("cpu", progress=raises)), grid=2, folds=0)


def test_errors_raise_with_the_library_message(tmp_path):
    with pytest.raises(fitmat.Error) as e:
        fitmat.Dataset(tmp_path / "missing")
    assert "missing" in str(e.value) and e.value.status in (fitmat.Status.BAD_INPUT, fitmat.Status.IO)
    # Each status raises its own subclass, and the ones that mean a standard error are that too.
    assert type(e.value) is {fitmat.Status.BAD_INPUT: fitmat.BadInputError, fitmat.Status.IO: fitmat.IOFailure}[e.value.status]
    assert issubclass(fitmat.IOFailure, OSError) and issubclass(fitmat.InvalidArgumentError, ValueError)
    with pytest.raises(ValueError, match="encoding must be one of"):
        fitmat.fit_options(encoding="u12")
    with pytest.raises(fitmat.Error):
        fitmat.Material.load(tmp_path / "missing")
    with pytest.raises(ValueError):
        fitmat.Context("tpu")
    with pytest.raises(TypeError, match="Material.load"):
        fitmat.Material()   # only the library makes one


def test_closed_handles_raise(scan):
    ds = fitmat.Dataset(scan)
    ds.close()
    with pytest.raises(ValueError):
        ds.grids(4)
    ds.close()  # twice is fine
    with fitmat.Context("cpu") as ctx:
        assert ctx.device[0] == "cpu"


def test_plots_draw(scan, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fitmat import plot

    g = fitmat.Dataset(scan).grids(4)
    plot.curves(g, g)
    plot.error_map(g, g)
    plot.missing_map(g, 10)
    plt.savefig(tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 1000
