"""A run's fixed inputs, made once before SUMO starts: :class:`RunSetup`.

:func:`prepare_run` places the net and the saved warm-up state inside the results tree
(:mod:`sumo_bridge.traffic_state`), writes the route file and the ``run.sumocfg`` that lets
``stplan replay`` show the run, and gathers what every later part reads: the scenario, the
net and its road frame, the truck's SUMO footprint and SUMO's command line. Nothing in it
changes while the run goes.
"""
from __future__ import annotations

import hashlib
import os
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .demand import write_routes
from .detectors import detector_args
from .network import Network, place_network
from .outputs import sumo_output_args
from .record import RunRecord
from .roadframe import RoadFrame
from .scenario_tables import EgoGeometry
from .scenario import Scenario
from .sumocfg import SUMOCFG, write_sumocfg
from .traffic_state import RunInputs, TrafficState, adopt_state, ensure_state, traffic_args, warmup_steps

__all__ = ["RunSetup", "prepare_run", "ego_geometry", "sumo_args"]


def ego_geometry(payload_kg: float, payload_cg_m: float | None = None) -> EgoGeometry:
    """SUMO footprint of the ego from the vehicle parameters (overall length, width)."""
    from stplan.vehicle import make_params

    p = make_params(payload_kg, payload_cg_m=payload_cg_m)
    length = p.x_front + p.c + p.trailer_rear
    return EgoGeometry(length=float(length), width=float(max(p.tractor_width, p.trailer_width)),
                       front_to_rear_axle=float(p.x_front - p.x_rear))


@dataclass(frozen=True)
class RunSetup:
    """The fixed inputs of one run."""

    sc: Scenario
    run_dir: Path  # the (partial) run folder the run writes into
    net: Network
    frame: RoadFrame  # stations and offsets along the road (docs/road.md)
    geom: EgoGeometry  # the truck's SUMO footprint
    state: TrafficState | None  # the saved warm-up the run starts from (None: SUMO begins at 0)
    routes: Path  # the route file
    sumo_args: tuple[str, ...]  # SUMO's command line (without the binary)
    log: Path  # SUMO's message log

    @property
    def road_end(self) -> float:
        """Station of the end of the road [m]."""
        return self.net.length if self.frame.straight else self.net.reference.s_end


def sumo_args(sc: Scenario, net: Network, routes: Path, state: TrafficState | None, run_dir: Path,
              truck_id: str) -> list[str]:
    """SUMO's command line for a run: the net, routes, traffic options, where it starts, its outputs
    (the SSM device on the controlled truck ``truck_id``)."""
    start = ["--load-state", str(state.file)] if state is not None else ["--begin", "0"]
    args = ["-n", str(net.net_file), "-r", str(routes), *traffic_args(sc), *start]
    return args + sumo_output_args(sc, run_dir, truck_id) + detector_args(sc, net, run_dir)


def prepare_run(sc: Scenario, run_dir: Path, rec: RunRecord, inputs: RunInputs | None = None) -> RunSetup:
    """Place the net and the saved state, write the routes and ``run.sumocfg``; the run's setup.

    The time spent making a saved state goes to ``rec.wall["warmup_s"]``, the rest to
    ``rec.wall["setup_s"]``; the summary keys of the inputs to ``rec.inputs``. SUMO's SSM device
    goes on the record's truck (``rec.truck_id``).
    """
    t0 = _time.perf_counter()
    inp = inputs or RunInputs()
    root = Path(inp.shared_dir) if inp.shared_dir is not None else run_dir
    net = place_network(sc.road, root, inp.net_file)
    if inp.state_file is not None and warmup_steps(sc):
        state = adopt_state(sc, net, Path(inp.state_file).parent, root)
    else:
        state = ensure_state(sc, net, root)
    rec.wall["warmup_s"] = state.build_s if state is not None else 0.0
    rec.inputs = input_keys(run_dir, net, state)
    if state is not None:
        rec.event("traffic_state", state.time_s, file=rec.inputs["state_file"], key=state.key, made=state.made,
                  build_s=state.build_s)
    frame = RoadFrame(net)
    geom = ego_geometry(sc.ego.payload_kg)
    # with a saved state the background demand comes from the state: the run adds the truck's type
    routes = write_routes(run_dir / "routes.rou.xml", sc, net, geom, background=state is None)
    write_sumocfg(run_dir / SUMOCFG, net.net_file, routes, state.file if state else None,
                  traffic_args(sc) + ([] if state else ["--begin", "0"]),
                  comment=f"{sc.name}: the road and the traffic of this run. The truck is driven by stplan "
                          "over TraCI: 'stplan replay' of this folder with its gui option shows it.")
    setup = RunSetup(sc, run_dir, net, frame, geom, state, routes, tuple(sumo_args(sc, net, routes, state, run_dir, rec.truck_id)),
                     run_dir / "sumo.log")
    rec.wall["setup_s"] = _time.perf_counter() - t0 - rec.wall["warmup_s"]
    return setup


def input_keys(run_dir: Path, net: Network, state: TrafficState | None) -> dict[str, Any]:
    """Summary keys naming the run's net and saved state (paths relative to the run folder)."""

    def rel(p: Path) -> str:
        return Path(os.path.relpath(Path(p).absolute(), Path(run_dir).absolute())).as_posix()

    keys: dict[str, Any] = {"warmup_source": "state" if state is not None else "none", "net_file": rel(net.net_file),
                            "net_sha256": hashlib.sha256(Path(net.net_file).read_bytes()).hexdigest()}
    if state is not None:
        keys.update(state_file=rel(state.file), state_key=state.key, state_sha256=state.sha256, state_time_s=state.time_s)
    return keys
