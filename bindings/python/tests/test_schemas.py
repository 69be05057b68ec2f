"""Every JSON document of the C API against its versioned schema in docs/schemas (docs/capi.md):
the grids, a fit, a diagnosis, a comparison and a calibration, each made through the library."""
import json
import os
import subprocess
from pathlib import Path

import jsonschema
import pytest

import fitmat

ROOT = Path(__file__).resolve().parents[3]
SCHEMAS = ROOT / "docs" / "schemas"
CLI = os.environ.get("FITMAT_CLI") or str(ROOT / "build" / "tools" / "fitmat")


def run(*args):
    return subprocess.run([CLI, *map(str, args)], check=True, capture_output=True, text=True)


def check(name, document):
    schema = json.loads((SCHEMAS / f"{name}.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.Draft202012Validator(schema).validate(document)
    assert document["schema"] == f"fitmat-{name}/1"
    # The schema can fail: the same document without its version does not validate.
    broken = dict(document)
    del broken["schema"]
    assert not jsonschema.Draft202012Validator(schema).is_valid(broken)


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    d = tmp_path_factory.mktemp("schemas") / "kapton"
    run("synth", d, "--material", "kapton", "--steps", "30", "--subrays", "4", "--seed", "3")
    return d


def test_grids(scan, tmp_path):
    run("grids", scan, "--grid", "4", "--json", tmp_path / "g.json", "--quiet")   # fm_scan_grids_json
    check("grids", json.loads((tmp_path / "g.json").read_text()))


def test_fit_diagnosis_and_comparison(scan, tmp_path):
    ds = fitmat.Dataset(scan)
    material, report = fitmat.fit(ds, grid=4, folds=2)
    check("fit", report)
    check("diagnosis", fitmat.diagnose(ds, grid=4, effects=["saturation", "angle_offset"]))
    sim = fitmat.simulate(material, scan / "experiment.json", tmp_path / "sim")
    check("comparison", fitmat.compare(material, ds, sim))


def test_calibration(tmp_path):
    run("synth", tmp_path / "panel", "--material", "panel_white", "--steps", "10", "--subrays", "4")
    run("calibrate", tmp_path / "panel", "--json", tmp_path / "k.json")   # fm_calibrate
    check("calibration", json.loads((tmp_path / "k.json").read_text()))
