"""The `stplan decide` command line contract."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from stplan import decision as D
from stplan.cli import main

KEYS = ["E_r", "E_ra", "E_steer", "change", "D_safe", "D_sp"]


def _run(capsys, *args):
    code = main(["decide", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_contract(capsys):
    code, out, err = _run(capsys, "--mu", "0.6", "--speed", "100", "--lead-speed", "60", "--gap", "40", "--json")
    assert code == 0 and err == ""
    obj = json.loads(out)
    assert list(obj) == KEYS
    assert isinstance(obj["change"], bool)
    d = D.decide(0.6, 100 / 3.6, 60 / 3.6, 40.0)
    for key in KEYS:
        assert obj[key] == pytest.approx(getattr(d, key), abs=1e-12)
    # eq 6 by hand for 100 km/h behind 60 km/h: 35.1975 m; eq 7: E_steer * D_safe + 10 m
    assert obj["D_safe"] == pytest.approx(35.1975, abs=1e-4)
    assert obj["D_sp"] == pytest.approx(obj["E_steer"] * obj["D_safe"] + 10.0, abs=1e-9)


def test_accelerations_and_no_lead(capsys):
    code, out, _ = _run(capsys, "--mu", "0.6", "--speed", "100", "--lead-speed", "60", "--gap", "40",
                        "--lead-acc", "-5", "--subj-acc", "1", "--json")
    assert code == 0
    d = D.decide(0.6, 100 / 3.6, 60 / 3.6, 40.0, a_subj=1.0, a_sur=-5.0)
    assert json.loads(out)["E_steer"] == pytest.approx(d.E_steer, abs=1e-12)
    code, out, _ = _run(capsys, "--mu", "0.2", "--speed", "110", "--json")  # no lead vehicle
    obj = json.loads(out)
    assert code == 0 and obj["E_ra"] == 0.0 and obj["change"] is False


def test_mu_above_one_is_clipped(capsys):
    outs = [json.loads(_run(capsys, "--mu", mu, "--speed", "80", "--lead-speed", "70", "--gap", "30", "--json")[1])
            for mu in ("1.0", "1.2")]
    assert outs[0] == outs[1]


def test_table_output(capsys):
    code, out, _ = _run(capsys, "--mu", "0.6", "--speed", "100", "--lead-speed", "60", "--gap", "40")
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[0].startswith("mu 0.6, truck 100 km/h, lead 60 km/h at 40 m")
    assert [line.split()[0] for line in lines[1:]] == KEYS
    assert "yes" in lines[4]


def test_show_membership(capsys):
    code, out, _ = _run(capsys, "--show-membership")
    assert code == 0
    obj = json.loads(out)
    assert obj == json.loads(json.dumps(D.membership_table()))
    assert obj["rules"]["FIS1"]["table"][0] == ["ZO", "PS", "PS", "PB", "PB"]


@pytest.mark.parametrize("args", [
    ["--mu", "0", "--speed", "100", "--lead-speed", "60", "--gap", "40"],
    ["--mu", "1.21", "--speed", "100", "--lead-speed", "60", "--gap", "40"],
    ["--mu", "nan", "--speed", "100", "--lead-speed", "60", "--gap", "40"],
    ["--mu", "0.6", "--speed", "-1", "--lead-speed", "60", "--gap", "40"],
    ["--mu", "0.6", "--speed", "100", "--lead-speed", "-60", "--gap", "40"],
    ["--mu", "0.6", "--speed", "100", "--lead-speed", "60", "--gap", "0"],
    ["--mu", "0.6", "--speed", "100", "--lead-speed", "60", "--gap", "-5"],
    ["--mu", "0.6", "--speed", "100", "--gap", "40"],  # finite gap needs the lead speed
    ["--speed", "100"],
    ["--mu", "0.6", "--speed", "100", "--bogus"],
    ["--mu", "x", "--speed", "100"],
])
def test_bad_arguments_exit_2_with_one_line(capsys, args):
    code, out, err = _run(capsys, *args)
    assert code == 2
    assert out == ""
    assert err.startswith("error: ") and err.count("\n") == 1


def test_console_script_subprocess():
    exe = Path(sys.executable).with_name("stplan")
    if not exe.exists():
        pytest.skip("stplan console script not installed in this environment")
    res = subprocess.run([str(exe), "decide", "--mu", "0.6", "--speed", "100", "--lead-speed", "60", "--gap", "40",
                          "--json"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0
    assert list(json.loads(res.stdout)) == KEYS and res.stderr == ""
