"""Dependencies point analysis -> sumo_bridge -> stplan: the planner core never loads SUMO."""
import subprocess
import sys

CODE = """
import sys
import stplan.decision, stplan.path, stplan.pso, stplan.cluster, stplan.baselines, stplan.cost
import stplan.planner, stplan.vehicle, stplan.vehicle.boundary, stplan.stability, stplan.stability.boundary
from stplan.cli import main
main(["plan", "--mu", "0.6", "--load", "40", "--speed", "100", "--boundary", "unconstrained", "--json"])
bad = sorted(m for m in sys.modules if m.split(".")[0] in {"libsumo", "traci", "sumolib", "sumo_bridge", "analysis"})
print("LOADED", bad)
"""


def test_stplan_never_imports_sumo_or_the_layers_above():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120, check=True).stdout
    assert out.strip().splitlines()[-1] == "LOADED []"
