"""`fitmat batch` and its Dask twin: the same outputs from both, and the pages
checked in a real browser (Debian's headless Chromium through its ChromeDriver)."""
import csv
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

import fitmat
from fitmat import cluster

ROOT = Path(__file__).resolve().parents[3]
CLI = os.environ.get("FITMAT_CLI") or str(ROOT / "build" / "tools" / "fitmat")
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"

# Small enough for CI: 30 steps, 4 sub-rays, a 4 x 4 grid, 2 folds.
OPTIONS = dict(grid=4, folds=2)


def run(*args, check=True):
    return subprocess.run([CLI, *map(str, args)], check=check, capture_output=True, text=True)


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    root = tmp_path_factory.mktemp("library")
    for seed, material in enumerate(["kapton", "white_paint", "brushed_aluminium"], 11):
        run("synth", root / material, "--material", material, "--steps", "30", "--subrays", "4", "--seed", seed)
    (root / "broken").mkdir()
    (root / "broken" / "experiment.json").write_text("{ not json")
    return [root / "kapton", root / "white_paint", root / "broken", root / "brushed_aluminium"]


@pytest.fixture(scope="module")
def cli_batch(library, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "out"
    r = run("batch", *library, "--out", out, "--grid", OPTIONS["grid"], "--folds", OPTIONS["folds"], "--jobs", 2, "--progress", "lines",
            check=False)
    assert r.returncode == 1, r.stderr          # one dataset is broken
    assert "4 datasets: 3 fitted, 0 unchanged, 1 failed" in r.stdout
    return out


def without_timing(j):
    if isinstance(j, dict):
        return {k: without_timing(v) for k, v in j.items() if k not in ("seconds", "timing")}
    if isinstance(j, list):
        return [without_timing(v) for v in j]
    return j


def test_dask_outputs_equal_the_cli(library, cli_batch, tmp_path):
    out = tmp_path / "dask"
    lines = []
    outcomes = fitmat.batch(library, out, workers=2, log=lines.append, **OPTIONS)
    assert [o["status"] for o in outcomes] == ["fitted", "fitted", "failed", "fitted"]
    assert "experiment.json" in outcomes[2]["error"]
    assert len(lines) == 4
    # Two worker processes did the work.
    assert len({o["worker_pid"] for o in outcomes}) == 2
    assert (out / "summary.csv").read_text() == (cli_batch / "summary.csv").read_text()
    assert (out / "index.html").read_text() == (cli_batch / "index.html").read_text()
    for name in ("kapton", "white_paint", "brushed_aluminium"):
        a, b = cli_batch / name, out / name
        files = sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file())
        assert files == sorted(p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file())
        for f in ("fit.json", "diagnosis.json", "material.json"):
            assert without_timing(json.loads((a / f).read_text())) == without_timing(json.loads((b / f).read_text())), f"{name}/{f}"
        ja, jb = json.loads((a / "batch.json").read_text()), json.loads((b / "batch.json").read_text())
        assert ja["input_hash"] == jb["input_hash"]


def test_dask_skips_what_the_cli_fitted(library, cli_batch, tmp_path):
    out = tmp_path / "again"
    shutil.copytree(cli_batch, out)
    outcomes = fitmat.batch(library, out, workers=1, log=lambda s: None, **OPTIONS)
    assert [o["status"] for o in outcomes] == ["skipped", "skipped", "failed", "skipped"]


def test_an_existing_scheduler_by_address(library, cli_batch, tmp_path):
    # What `--scheduler tcp://host:8786` does, against a cluster started here.
    from dask.distributed import LocalCluster

    out = tmp_path / "remote"
    shutil.copytree(cli_batch, out)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        outcomes = fitmat.batch(library[:2], out, scheduler=c.scheduler_address, log=lambda s: None, **OPTIONS)
    assert [o["status"] for o in outcomes] == ["skipped", "skipped"]
    assert "kapton,skipped," in (out / "summary.csv").read_text()


def test_plan_names_as_the_cli(library):
    assert [i["name"] for i in cluster.plan(library + [library[0]])] == ["kapton", "white_paint", "broken", "brushed_aluminium", "kapton_2"]


@pytest.fixture(scope="module")
def browser():
    for exe in (CHROMIUM, CHROMEDRIVER):
        assert os.path.exists(exe), f"{exe} is missing: the test command installs Debian's chromium and chromium-driver"
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync", "--allow-file-access-from-files"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    yield driver
    driver.quit()


def images_loaded(driver):
    """(count, [src of every image that did not load])."""
    return driver.execute_script(
        "const im = [...document.images];"
        "return [im.length, im.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)];")


def test_index_in_chromium(browser, cli_batch):
    browser.get((cli_batch / "index.html").as_uri())
    count, broken = images_loaded(browser)
    assert count == 3 and broken == []
    rows = {r["name"]: r for r in csv.DictReader((cli_batch / "summary.csv").open())}
    for name in ("kapton", "white_paint", "brushed_aluminium"):
        fit = json.loads((cli_batch / name / "fit.json").read_text())
        cell = lambda cls: browser.execute_script(f"return document.querySelector('#row-{name} td.{cls}').textContent")
        assert float(cell("value")) == pytest.approx(fit["base"]["value"], rel=1e-3)
        assert float(cell("roughness")) == pytest.approx(fit["base"]["roughness"], rel=1e-3, abs=1e-6)
        assert float(cell("in_sample_mre").rstrip("%")) == pytest.approx(100 * fit["metrics"]["in_sample"]["mre"], abs=0.006)
        assert float(cell("held_out_mre").rstrip("%")) == pytest.approx(100 * fit["held_out"]["unsmoothed_mre"], abs=0.006)
        assert float(rows[name]["in_sample_mre"]) == pytest.approx(fit["metrics"]["in_sample"]["mre"], rel=1e-5)
        findings = json.loads((cli_batch / name / "diagnosis.json").read_text())["findings"]
        text = cell("findings")
        assert text == "none" if not findings else all(f["effect"] in text for f in findings)
    assert "experiment.json" in browser.execute_script("return document.querySelector('#row-broken td.error').textContent")


def test_report_in_chromium(browser, cli_batch):
    browser.get((cli_batch / "kapton" / "report.html").as_uri())
    count, broken = images_loaded(browser)
    assert count >= 4 and broken == []
    fit = json.loads((cli_batch / "kapton" / "fit.json").read_text())
    text = lambda id_: browser.execute_script(f"return document.getElementById('{id_}').textContent")
    assert float(text("value")) == pytest.approx(fit["base"]["value"], rel=1e-3)
    assert float(text("in_sample_mre").rstrip("%")) == pytest.approx(100 * fit["metrics"]["in_sample"]["mre"], abs=0.006)
    browser.get((cli_batch / "kapton" / "diagnosis" / "report.html").as_uri())
    count, broken = images_loaded(browser)
    assert count >= 1 and broken == []
