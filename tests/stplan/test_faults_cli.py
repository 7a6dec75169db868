"""Fault injection for the command line and the overwrite rule (issue 10; docs/faults.md).

Bare groups print their help; every command spells progress and overwrite the same; the
physical ranges are the same in every command and the scenario schema (stplan.limits);
the writers of cluster, lane-change and figure files follow stplan.outdir.
"""
from __future__ import annotations

import errno
import os
from pathlib import Path

import click
import pytest

from stplan import limits
from stplan.cli import COMMANDS, LazyGroup, app, main
from stplan.errors import InputError
from stplan.outdir import MARKER, check_out_dir, clear_partial, output_kind, replace_dir, write_marker

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "case1.toml"


@pytest.mark.parametrize("argv", [[], ["vehicle"], ["cluster"], ["stability"]])
def test_bare_groups_print_their_help(argv, capsys):
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert cap.out.startswith("Usage: stplan") and "Commands:" in cap.out and "\n  " in cap.out
    assert cap.err == ""


def _all_commands():
    """(name, click command) of every leaf command of the stplan CLI."""
    ctx = click.Context(app)
    for name in COMMANDS:
        cmd = LazyGroup.get_command(app, ctx, name)
        if isinstance(cmd, click.Group):
            for sub in cmd.list_commands(ctx):
                yield f"{name} {sub}", cmd.get_command(ctx, sub)
        else:
            yield name, cmd


WRITERS = {"simulate", "batch", "case-studies", "demo", "stability dataset", "stability train", "stability calibrate",
           "stability evaluate", "cluster build", "cluster show", "vehicle lane-change", "vehicle frf", "replay"}
PROGRESS = {"simulate", "batch", "case-studies", "demo", "stability dataset", "stability train", "stability evaluate",
            "cluster build", "replay"}


def test_progress_and_overwrite_flags_are_named_the_same_everywhere():
    seen = {}
    for name, cmd in _all_commands():
        opts = {o for p in cmd.params for o in getattr(p, "opts", []) + getattr(p, "secondary_opts", [])}
        seen[name] = opts
        assert not opts & {"--quiet", "--force", "--no-overwrite", "-q"}, (name, opts)
        assert ("--overwrite" in opts) == (name in WRITERS), name
        assert ("--no-progress" in opts) == (name in PROGRESS), name
    assert WRITERS | PROGRESS <= set(seen)


@pytest.mark.parametrize("argv", [
    ["decide", "--mu", "0.6", "--lead-speed", "60", "--gap", "40", "--speed"],
    ["plan", "--mu", "0.6", "--load", "40", "--speed"],
    ["vehicle", "srt", "--load", "40", "--speed"],
    ["vehicle", "frf", "--load", "40", "--speed"],
    ["vehicle", "lane-change", "--path", "quintic", "--mu", "0.6", "--load", "40", "--out", "x", "--speed"],
    ["scenario", str(CASE1), "--set"],
])
@pytest.mark.parametrize("speed", ["5000", "131", "5"])
def test_truck_speed_has_one_range_in_every_command(one_error, argv, speed, capsys):
    value = [f"ego.speed_kmh={speed}"] if argv[-1] == "--set" else [speed]
    assert main(argv + value) == 2
    msg = one_error()
    assert "[20, 130]" in msg and "m/s" not in msg and "Python" not in msg


@pytest.mark.parametrize("argv", [
    ["decide", "--speed", "100", "--mu"],
    ["plan", "--load", "40", "--speed", "100", "--mu"],
    ["vehicle", "srt", "--load", "40", "--mu"],
    ["vehicle", "lane-change", "--path", "quintic", "--load", "40", "--speed", "80", "--out", "x", "--mu"],
    ["scenario", str(CASE1), "--set"],
])
def test_friction_has_one_range_in_every_command(one_error, argv, capsys):
    value = ["ego.mu=1.3"] if argv[-1] == "--set" else ["1.3"]
    assert main(argv + value) == 2
    assert "[0.05, 1.2]" in one_error()


def test_limits_module_is_what_the_scenario_schema_declares():
    import dataclasses

    from sumo_bridge.scenario import EgoConfig, ScriptedVehicle

    f = {x.name: x.metadata for x in dataclasses.fields(EgoConfig)}
    assert (f["mu"]["lo"], f["mu"]["hi"]) == (limits.MU.lo, limits.MU.hi)
    assert (f["speed_kmh"]["lo"], f["speed_kmh"]["hi"]) == (limits.TRUCK_SPEED.lo, limits.TRUCK_SPEED.hi)
    assert (f["payload_t"]["lo"], f["payload_t"]["hi"]) == (limits.PAYLOAD.lo, limits.PAYLOAD.hi)
    v = {x.name: x.metadata for x in dataclasses.fields(ScriptedVehicle)}
    assert (v["speed_kmh"]["lo"], v["speed_kmh"]["hi"]) == (limits.OTHER_SPEED.lo, limits.OTHER_SPEED.hi)


def test_plan_with_every_weight_zero_is_an_error(one_error, capsys):
    zero = ["--w-comfort", "0", "--w-speed", "0", "--w-offset", "0", "--w-efficiency", "0"]
    assert main(["plan", "--mu", "0.6", "--load", "40", "--speed", "100", "--boundary", "unconstrained", *zero]) == 2
    assert "at least one cost weight must be > 0" in one_error()


@pytest.mark.parametrize("argv", [
    ["cluster", "build", "--count", "2", "--particles", "4", "--iterations", "2", "--no-progress", "--out"],
    ["vehicle", "lane-change", "--path", "quintic", "--mu", "0.6", "--load", "40", "--speed", "80", "--out"],
])
def test_writers_refuse_a_folder_with_other_files(one_error, argv, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "paper.pdf").write_bytes(b"%PDF")
    assert main(argv + [str(out)]) == 2
    assert "is not empty and is not the output of an stplan command" in one_error()
    assert sorted(p.name for p in out.iterdir()) == ["paper.pdf"]


def test_lane_change_rerun_needs_overwrite_and_replaces_atomically(one_error, tmp_path, capsys):
    out = tmp_path / "lc"
    args = ["vehicle", "lane-change", "--path", "quintic", "--mu", "0.6", "--load", "40", "--speed", "80", "--out", str(out)]
    assert main(args) == 0
    before = (out / "metrics.json").read_bytes()
    capsys.readouterr()
    assert main(args) == 2
    assert "pass --overwrite" in one_error()
    assert (out / "metrics.json").read_bytes() == before
    assert main(args + ["--overwrite"]) == 0
    assert output_kind(out) == "lane-change" and not (tmp_path / "lc.partial").exists()


def test_figure_files_are_not_overwritten_without_the_flag(one_error, tmp_path, capsys):
    fig = tmp_path / "fig.png"
    fig.write_bytes(b"mine")
    assert main(["cluster", "show", "--plot", str(fig)]) == 2
    assert "pass --overwrite" in one_error()
    assert fig.read_bytes() == b"mine"
    assert main(["cluster", "show", "--plot", str(fig), "--overwrite"]) == 0
    assert fig.read_bytes()[:4] == b"\x89PNG"


def test_figure_in_a_pseudo_file_system_is_one_line(one_error, capsys):
    assert main(["cluster", "show", "--plot", "/proc/stplan.png"]) == 2
    assert "pseudo file system" in one_error()


def test_os_error_anywhere_is_one_line_exit_2(one_error, monkeypatch, capsys, tmp_path):
    import stplan.commands.decide as decide

    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "x"))

    monkeypatch.setattr(decide, "kmh_to_mps", disk_full)
    assert main(["decide", "--mu", "0.6", "--speed", "100"]) == 2
    msg = one_error()
    assert str(tmp_path / "x") in msg and "No space left on device" in msg


def test_replace_dir_keeps_the_old_folder_when_the_swap_fails(tmp_path, monkeypatch):
    old, new = tmp_path / "out", tmp_path / "out.partial"
    old.mkdir()
    (old / "a").write_text("old")
    new.mkdir()
    (new / "a").write_text("new")
    real = os.replace
    calls = []

    def failing(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        if Path(src) == new:
            raise OSError(errno.EIO, "injected")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OSError):
        replace_dir(new, old)
    monkeypatch.undo()
    assert (old / "a").read_text() == "old" and (new / "a").read_text() == "new"
    assert not list(tmp_path.glob(".out.old-*"))


def test_partial_folder_of_someone_else_is_never_removed(tmp_path):
    partial = tmp_path / "run.partial"
    partial.mkdir()
    (partial / "data.bin").write_bytes(b"1")
    with pytest.raises(InputError, match="not an stplan output under construction"):
        clear_partial(partial)
    assert (partial / "data.bin").exists()
    write_marker(partial, "run")
    clear_partial(partial)
    assert not partial.exists()


def test_marker_and_legacy_outputs_are_recognised(tmp_path):
    run = tmp_path / "legacy_run"
    run.mkdir()
    (run / "summary.json").write_text("{}")
    (run / "scenario.toml").write_text("")
    assert output_kind(run) == "run"
    (run / MARKER).write_text('{"kind": "batch"}')
    assert output_kind(run) == "batch"  # the marker decides
    with pytest.raises(InputError, match="holds the output of `stplan batch`, not of `stplan simulate`"):
        check_out_dir(run, "run", overwrite=True)


def test_set_options_parse_toml_values_and_refuse_a_missing_equals():
    """One parser for every --set (stplan simulate / batch / case-studies, benchmarks/eval_traffic.py)."""
    from stplan.commands._options import parse_sets, set_value

    got = parse_sets(["traffic.flow_veh_h_lane=800", "simulation.lateral_mode=fast", "outputs.fcd=true",
                      'planner.start="paper"', " road.alignment = curve_r800 ", "vehicles[0].speed_kmh=-20.5"])
    assert got == {"traffic.flow_veh_h_lane": 800, "simulation.lateral_mode": "fast", "outputs.fcd": True,
                   "planner.start": "paper", "road.alignment": "curve_r800", "vehicles[0].speed_kmh": -20.5}
    assert set_value("[1, 2]") == [1, 2] and set_value("false") is False and set_value("fastest") == "fastest"
    with pytest.raises(click.BadParameter, match="not KEY=VALUE"):
        parse_sets(["simulation.lateral_mode"])


def test_payload_cg_range_is_the_roll_models_and_the_schemas():
    import dataclasses

    from stplan.vehicle.params import payload_cg_range
    from sumo_bridge.scenario import EgoConfig

    assert (limits.PAYLOAD_CG.lo, limits.PAYLOAD_CG.hi) == pytest.approx(payload_cg_range())
    md = {x.name: x.metadata for x in dataclasses.fields(EgoConfig)}["payload_cg_m"]
    assert (md["lo"], md["hi"], md["lo_open"], md["unset"]) == (limits.PAYLOAD_CG.lo, limits.PAYLOAD_CG.hi, True, 0.0)


def test_utf8_bom_scenario_and_sweep_are_read(tmp_path, capsys):
    from analysis.sweep import load_sweep

    case1 = Path(__file__).resolve().parents[2] / "scenarios" / "case1.toml"
    scen = tmp_path / "bom.toml"
    scen.write_bytes(b"\xef\xbb\xbf" + case1.read_bytes())
    assert main(["scenario", str(scen)]) == 0
    assert "speed_kmh = 100.0" in capsys.readouterr().out  # was "Invalid statement (line 1, col 1)"
    sweep = tmp_path / "sweep.toml"
    sweep.write_bytes(b"\xef\xbb\xbf" + f'name = "s"\nbase = "{scen}"\n[axes]\n"planner.name" = ["stplan", "sigmoid"]\n'.encode())
    assert load_sweep(sweep).name == "s"


def test_dataset_onto_an_existing_empty_file_is_refused_before_simulating(one_error, tmp_path, capsys, monkeypatch):
    import stplan.stability.dataset as dataset

    def never(*args, **kwargs):
        raise AssertionError("the simulation started before the output was checked")

    monkeypatch.setattr(dataset, "generate_dataset", never)
    for name in ("d.parquet", "d.json"):
        empty = tmp_path / name
        empty.write_bytes(b"")
        for extra in ([], ["--overwrite"]):
            assert main(["stability", "dataset", "--out", str(tmp_path / "d.parquet"), "--no-progress", *extra]) == 2
            assert "is not an output of this command: it is never replaced" in one_error()
            assert empty.read_bytes() == b""
        empty.unlink()


def test_ctrl_c_says_interrupted_as_the_fault_table_does(one_error, capsys, monkeypatch):
    import stplan.cli as cli

    def abort(*args, **kwargs):
        raise click.exceptions.Abort()

    monkeypatch.setattr(cli.app, "main", abort)
    assert main(["decide"]) == 130
    assert one_error() == "error: interrupted"  # was "error: aborted"


def test_bspline_lane_change_outside_the_domain_falls_back_says_so_and_names_what_bound_ltr(tmp_path, capsys):
    import json

    out = tmp_path / "lc"
    assert main(["vehicle", "lane-change", "--path", "bspline", "--mu", "0.05", "--load", "40", "--speed", "130",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "lie outside the surrogate's training ranges" in err and "judged by the physics boundary" in err
    assert "the planner (physics boundary) found no feasible path" in err  # who judged, not "surrogate"
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] != "ok" and m["ltr_max"] == 1.0
    assert m["ltr_bound_by"] == m["status"]  # was "trailer" (with ltr_trailer_max 0.1) for a truck that left its path
    assert m["path_origin"]["boundary"] == "physics"


def test_extreme_cost_weights_are_one_line_not_numpys_overflow_warning(one_error, capsys):
    assert main(["plan", "--mu", "0.6", "--load", "40", "--speed", "100", "--w-comfort", "1e308"]) == 2
    err = capsys.readouterr().err
    assert "overflow" not in err
    assert "--w-comfort" in one_error(err) and "must be in [0, 1e+06] (the weights are relative), got 1e+308" in err
