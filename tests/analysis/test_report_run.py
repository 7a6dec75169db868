"""`stplan report RUN_DIR` on run folders of the real SUMO bridge, and the report's HTML in
headless Chromium (the `check_in_browser` fixture of conftest.py: it fails when chromium is
missing, unless STPLAN_SKIP_BROWSER=1).

The runs are short real co-simulations: case study 1 on an empty road in fast lateral mode
(a lane change completes in about 20 simulated seconds), and a run whose set-up fails
(netconvert failing, injected), whose folder says "failed".
"""
from __future__ import annotations

import base64
import json
import re
import shutil
from pathlib import Path

import pytest

from stplan.cli import main
from stplan.errors import SimulationError

from analysis.report import write_report

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "case1.toml"
QUIET = ["--set", "traffic.flow_veh_h_lane=0", "--set", "simulation.duration_s=40",
         "--set", "simulation.after_change_s=3", "--lateral-mode", "fast", "--no-progress"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A finished run and a failed one, from the real bridge."""
    tmp = tmp_path_factory.mktemp("run_report")
    ok = tmp / "results" / "ok"
    assert main(["simulate", str(CASE1), "--out", str(ok), *QUIET]) == 0
    bad = tmp / "results" / "failed"
    # a run that fails after its pre-flight (a broken artefact is refused before, writing nothing):
    # netconvert failing in the run's set-up, injected; the run still writes its folder
    def netconvert_fails(*args, **kwargs):
        raise SimulationError("netconvert failed: injected fault (test)")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("sumo_bridge.setup.place_network", netconvert_fails)
        assert main(["simulate", str(CASE1), "--out", str(bad), *QUIET]) == 1
    return ok, bad


def _copy(run: Path, tmp_path: Path) -> Path:
    dst = tmp_path / run.name
    shutil.copytree(run, dst, ignore=shutil.ignore_patterns("report*"))
    return dst


def _md_keys(md: str) -> set[str]:
    """First cells of the Markdown table rows."""
    return {m.group(1) for m in re.finditer(r"(?m)^\| (\S+)\s+\|", md)}


def test_report_of_one_run_folder(runs, tmp_path, capsys):
    run = _copy(runs[0], tmp_path)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["simulation"] == "ran" and summary["lane_change_executed"]
    assert main(["report", str(run)]) == 0
    assert f"report: {run / 'report.html'}" in capsys.readouterr().err
    md = (run / "report.md").read_text()
    # every scalar of the summary is in the summary table, whatever keys the bridge writes
    scalars = {k for k, v in summary.items() if v is None or isinstance(v, (bool, int, float, str))}
    assert scalars <= _md_keys(md), scalars - _md_keys(md)
    # every event kind of the run, in the order of the file
    kinds = [json.loads(line)["event"] for line in (run / "events.jsonl").read_text().splitlines()]
    assert {"decision", "lane_change_start", "lane_change_end"} <= set(kinds)
    rows = re.findall(r"(?m)^\|\s+[\d.]+ \|\s+[-\d.]+ \| (\w+)\s+\|", md)
    assert rows == kinds
    # the figure: a real picture, in report_files/ for the Markdown and embedded in the HTML
    png = run / "report_files" / "run_timeseries.png"
    assert "](report_files/run_timeseries.png)" in md and png.stat().st_size > 20_000
    html = (run / "report.html").read_text()
    embedded = re.findall(r"src='data:image/png;base64,([^']+)'", html)
    assert len(embedded) == 1 and base64.b64decode(embedded[0]) == png.read_bytes()
    assert "<script" not in html and "http://" not in html and "https://" not in html
    # the run itself was only read
    assert json.loads((run / "summary.json").read_text()) == summary


def test_new_summary_keys_appear_without_a_code_change(runs, tmp_path):
    run = _copy(runs[0], tmp_path)
    summary = json.loads((run / "summary.json").read_text())
    summary.update({"outcome": "completed", "min_ttc_s": 2.75, "margins": {"lateral_m": 0.4}, "trace": [1, 2]})
    (run / "summary.json").write_text(json.dumps(summary))
    (run / "summary_fields.json").write_text(json.dumps({"min_ttc_s": {"meaning": "smallest time-to-collision", "unit": "s"}}))
    md, _ = write_report(run)
    text = md.read_text()
    assert {"outcome", "min_ttc_s", "margins.lateral_m"} <= _md_keys(text) and "trace" not in _md_keys(text)
    assert re.search(r"(?m)^\| min_ttc_s\s+\| 2\.75\s+\| smallest time-to-collision; s\s+\|", text)


def test_report_of_a_failed_run_says_why(runs, tmp_path):
    run = _copy(runs[1], tmp_path)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["simulation"] == "failed"
    md, html = write_report(run)
    text = md.read_text()
    assert "outcome **failed** (the simulation failed)" in text and summary["error"].split("(")[0].strip() in text
    assert "error" in _md_keys(text)


def test_folder_of_runs_reports_each_and_empty_folder_is_an_input_error(runs, tmp_path, capsys):
    parent = tmp_path / "results"
    parent.mkdir()
    for r in runs:
        _copy(r, parent)
    assert main(["report", str(parent)]) == 0
    md = (parent / "report.md").read_text()
    assert "## Run `ok`" in md and "## Run `failed`" in md
    assert (parent / "report_files" / "ok_timeseries.png").is_file()
    empty = tmp_path / "empty"
    empty.mkdir()
    capsys.readouterr()
    assert main(["report", str(empty)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "holds no stplan results" in err[0]


def test_run_report_in_a_browser_at_1280_px(runs, tmp_path, check_in_browser):
    run = _copy(runs[0], tmp_path)
    _, html = write_report(run)
    found = check_in_browser(html)
    assert len(found["images"]) == 1 and found["tables"] == 3  # the outcome table every report starts with, then two
