"""Dependencies point analysis -> sumo_bridge -> stplan: the planner core never loads SUMO.

Checked at run time, in a fresh interpreter: every module of a package imported (walked with
``pkgutil``, so a new module is covered without an edit here), then ``sys.modules`` must hold
nothing of the layers above it. The static graph of every import, lazy ones included, is
checked by tests/test_imports.py.
"""
import subprocess
import sys

import pytest

WALK = """
import importlib, pkgutil, sys
import {package}
for info in pkgutil.walk_packages({package}.__path__, "{package}."):
    importlib.import_module(info.name)
"""

REPORT = """
bad = sorted(m for m in sys.modules if m.split(".")[0] in {forbidden!r})
print("LOADED", bad)
"""

PLAN = """
from stplan.cli import main
main(["plan", "--mu", "0.6", "--load", "40", "--speed", "100", "--boundary", "unconstrained", "--json"])
"""


def _loaded(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True).stdout
    return out.strip().splitlines()[-1]


@pytest.mark.parametrize(("package", "forbidden"), [
    ("stplan", {"libsumo", "traci", "sumolib", "sumo_bridge", "analysis"}),
    ("sumo_bridge", {"analysis"}),
])
def test_no_module_of_a_package_loads_the_layers_above(package, forbidden):
    code = WALK.format(package=package) + REPORT.format(forbidden=sorted(forbidden))
    assert _loaded(code) == "LOADED []"


def test_stplan_plan_runs_without_the_layers_above():
    code = "import sys\n" + PLAN + REPORT.format(forbidden=["libsumo", "traci", "sumolib", "sumo_bridge", "analysis"])
    assert _loaded(code) == "LOADED []"
