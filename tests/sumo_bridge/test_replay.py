"""Run folders are self-contained and replay: `stplan replay RUN_DIR [--gui]` with the real SUMO.

The sumo-gui tests run the real sumo-gui under Xvfb (Debian ``xvfb``: ``xvfb-run``; ``make
sysdeps`` installs it). A missing xvfb-run FAILS them, unless ``STPLAN_SKIP_GUI=1`` skips
them on purpose.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from stplan.cli import main
from stplan.errors import SimulationError
from sumo_bridge.network import sumo_binary
from sumo_bridge.replay import NOT_COMPARED, compare_summaries

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "case1.toml"
STPLAN = Path(sys.executable).with_name("stplan")
# case 1 in some traffic, short: the truck decides after about 6 s, changes and settles
SETS = {"traffic.flow_veh_h_lane": 1200, "traffic.warmup_s": 20.0, "simulation.duration_s": 20.0,
        "simulation.after_change_s": 3.0, "vehicles[0].offset_m": 200.0}
EGO_RGB = (255, 102, 0)  # the truck's colour in sumo-gui (vType color "1,0.4,0", sumo_bridge/demand.py)


def _sets(sets: dict) -> list[str]:
    return [a for k, v in sets.items() for a in ("--set", f"{k}={v}")]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One finished run (stplan simulate) with its own, empty net cache."""
    tmp = tmp_path_factory.mktemp("replay")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("STPLAN_CACHE_DIR", str(tmp / "cache"))
        rc = main(["simulate", str(CASE1), "--out", str(tmp / "run"), "--no-progress", *_sets(SETS)])
    assert rc == 0
    return tmp / "run", tmp / "cache"


def _summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


def test_run_folder_holds_what_it_needs(recorded):
    run, cache = recorded
    s = _summary(run)
    assert s["simulation"] == "ran" and s["lane_change_executed"], s.get("error")
    assert s["warmup_source"] == "state" and s["state_time_s"] == pytest.approx(20.0)
    # the net and the saved warm-up live in the run folder, named relative to it
    assert s["net_file"].startswith("nets/") and (run / s["net_file"]).is_file()
    assert s["state_file"] == f"states/{s['state_key']}/state.xml.gz" and (run / s["state_file"]).is_file()
    for name in ("scenario.toml", "run.sumocfg", "routes.rou.xml", "tripinfo.parquet", "ssm.parquet", "ssm.xml",
                 "summary_fields.json", "timeseries.parquet", "events.jsonl"):
        assert (run / name).is_file(), name
    assert {"warmup_source", "net_file", "state_file", "state_key", "state_sha256"} <= set(json.loads(
        (run / "summary_fields.json").read_text()))
    assert len(pd.read_parquet(run / "tripinfo.parquet")) > 10  # SUMO's tripinfo of the traffic
    # nothing in the folder points into the user's net cache
    for p in run.rglob("*"):
        if p.is_file() and p.suffix != ".gz":
            assert str(cache) not in p.read_text(errors="replace"), p
    # SUMO's own tools open it: the net, the saved traffic and the run's route file
    proc = subprocess.run([sumo_binary("sumo"), "-c", str(run / "run.sumocfg"), "--end", "25"], cwd="/",
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Error" not in proc.stderr


def test_replay_gives_the_recorded_summary_and_catches_a_difference(recorded, tmp_path, capsys):
    run, _ = recorded
    # the folder stands alone: moved elsewhere, it replays
    moved = tmp_path / "elsewhere" / "run"
    shutil.copytree(run, moved)
    capsys.readouterr()
    assert main(["replay", str(moved), "--no-progress", "--out", str(tmp_path / "rerun")]) == 0
    err = capsys.readouterr().err
    assert "the same summary" in err and "not compared: " + ", ".join(NOT_COMPARED) in err
    diffs, n = compare_summaries(_summary(run), _summary(tmp_path / "rerun"))
    assert diffs == [] and n > 80
    # a recorded value the rerun does not give: exit 1, one line naming the key
    s = _summary(moved)
    s["ltr_max"] = s["ltr_max"] + 0.01
    (moved / "summary.json").write_text(json.dumps(s))
    assert main(["replay", str(moved), "--no-progress"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: the replay of") and "ltr_max (recorded" in err and "\n" not in err
    # not a run folder / --out inside the run folder: bad input
    assert main(["replay", str(tmp_path), "--no-progress"]) == 2
    assert main(["replay", str(moved), "--out", str(moved / "x"), "--no-progress"]) == 2
    assert main(["replay", str(moved), "--delay", "10"]) == 2  # --delay goes with --gui


def _xvfb_run() -> str:
    exe = shutil.which("xvfb-run")
    if exe:
        return exe
    if os.environ.get("STPLAN_SKIP_GUI") == "1":
        pytest.skip("STPLAN_SKIP_GUI=1: the sumo-gui tests are skipped")
    pytest.fail("xvfb-run is not installed: `make sysdeps` installs it (Debian package xvfb), "
                "or set STPLAN_SKIP_GUI=1 to skip the sumo-gui tests on purpose", pytrace=False)


def _gui_command(run: Path, *extra: str) -> list[str]:
    return [_xvfb_run(), "-a", "-s", "-screen 0 1600x1200x24", str(STPLAN), "replay", str(run), "--gui", *extra]


def test_replay_in_sumo_gui_with_a_screenshot(recorded, tmp_path):
    from PIL import Image

    run, _ = recorded
    shot = tmp_path / "view.png"
    proc = subprocess.run(_gui_command(run, "--delay", "0", "--screenshot", str(shot), "--out", str(tmp_path / "rerun"),
                                       "--close-gui"), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    assert "the same summary" in proc.stderr
    diffs, _ = compare_summaries(_summary(run), _summary(tmp_path / "rerun"))
    assert diffs == []
    # sumo-gui wrote SUMO's outputs when it closed: the same as libsumo's
    for name in ("tripinfo.parquet", "ssm.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(run / name), pd.read_parquet(tmp_path / "rerun" / name))
    # SUMO's own screenshot of the view: the size the help states, not blank, the truck on it
    img = Image.open(shot).convert("RGB")
    assert img.size == (1200, 600)
    colours = img.getcolors(maxcolors=1 << 20)
    assert len(colours) >= 4
    # not one uniform colour: the road and the vehicles cover about 4.5 % of the 1200 x 600 view at this zoom
    assert max(n for n, _ in colours) < 0.98 * img.width * img.height
    assert any(n >= 20 and all(abs(c - e) <= 40 for c, e in zip(rgb, EGO_RGB)) for n, rgb in colours)
    # sumo-gui opens the run's own configuration (it validates the files against SUMO's schemas)
    proc = subprocess.run([_xvfb_run(), "-a", sumo_binary("sumo-gui"), "-c", str(run / "run.sumocfg"), "--start",
                           "--quit-on-end", "--end", "25"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "Error" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr


def test_replay_screenshot_under_plain_xvfb_run_is_1200_by_600_and_returns(recorded, tmp_path):
    """``xvfb-run -a stplan replay RUN --gui --screenshot F`` (xvfb-run's own 1280 x 1024 screen): the command
    returns, and the picture is the 1200 x 600 px the help states (it was sumo-gui's view, 1190 x 385 px)."""
    from PIL import Image

    run, _ = recorded
    shot = tmp_path / "plain.png"
    try:
        sumo_binary("sumo-gui")
    except SimulationError:
        pytest.skip("sumo-gui is not installed")
    proc = subprocess.run([_xvfb_run(), "-a", str(STPLAN), "replay", str(run), "--gui", "--delay", "0", "--screenshot",
                           str(shot)], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    assert "the same summary" in proc.stderr and "warning: sumo-gui" not in proc.stderr, proc.stderr
    with Image.open(shot) as img:
        assert img.size == (1200, 600) and img.format == "PNG"
        colours = img.convert("RGB").getcolors(maxcolors=1 << 20)
    assert any(n >= 20 and all(abs(c - e) <= 40 for c, e in zip(rgb, EGO_RGB)) for n, rgb in colours)  # the truck


def _session_processes(sid: int) -> dict[int, str]:
    """pid -> command line of the processes in session ``sid`` (Linux /proc)."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            if int(fields[3]) == sid:
                out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError, IndexError):
            continue
    return out


def test_replay_gui_stays_open_until_the_user_closes_it(recorded):
    run, _ = recorded
    proc = subprocess.Popen(_gui_command(run, "--delay", "5"), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            text=True, start_new_session=True)
    try:
        lines = []
        for line in proc.stderr:  # until the run has ended and the window is left open
            lines.append(line)
            if "sumo-gui stays open" in line:
                break
        assert lines and "sumo-gui stays open" in lines[-1], "".join(lines)
        gui = {pid: cmd for pid, cmd in _session_processes(proc.pid).items() if "sumo-gui " in cmd and "xvfb" not in cmd}
        assert len(gui) == 1, gui
        (pid, cmd), = gui.items()
        assert "--quit-on-end" not in cmd and "--delay 5" in cmd
        # the run is over, but sumo-gui is open and the replay waits for it
        assert proc.poll() is None
        os.kill(pid, signal.SIGINT)  # the user closes sumo-gui
        rest = proc.stderr.read()
        assert proc.wait(timeout=120) == 0, rest
        assert "the same summary" in rest
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
