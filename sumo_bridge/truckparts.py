"""The per-truck parts of a run that the runner makes for the ego and :mod:`sumo_bridge.fleetrun`
for each automated truck: its observer and the planner's path source of a change."""
from __future__ import annotations

from stplan.services import PathSource

from .observe import Observer
from .setup import RunSetup
from .truckspec import TruckSpec

__all__ = ["observer_of", "path_source", "ROAD_END_MARGIN"]

ROAD_END_MARGIN = 50.0  # a truck is done when its front is this close to the end of the road [m]


def observer_of(api, setup: RunSetup, spec: TruckSpec, lanes: tuple[int, ...] | None = None) -> Observer:
    """The observer of the truck ``spec``: the manoeuvre's two lanes and those either side of the
    truck's (an evasion may go to either), or ``lanes``; accelerations predicted with the policy's trend."""
    from stplan.traffic import AccelTrend

    from .controller import policy_config

    sc = setup.sc
    cfg = policy_config(sc)
    if lanes is None:
        lanes = tuple(sorted({spec.lane, spec.target_lane, *(x for x in (spec.lane - 1, spec.lane + 1)
                                                            if 0 <= x < setup.net.lanes)}))
    observer = Observer(api, setup.net, spec.vid, sc.simulation.sensing_range_m, lanes=lanes,
                        trend=AccelTrend(sc.simulation.step_s, cfg.accel_trend_s, cfg.accel_hard_brake), frame=setup.frame)
    observer.subscribe()
    return observer


def path_source(setup: RunSetup, origin: int, target: int, payload_cg_m: float | None) -> PathSource | None:
    """The scenario planner's candidates for a change from lane ``origin`` to ``target`` (None: the
    ``sumo`` planner plans nothing)."""
    sc, net = setup.sc, setup.net
    if sc.planner.name == "sumo":
        return None
    offset = net.lane_centres_y[target] - net.lane_centres_y[origin]
    return PathSource(sc.planner, offset, payload_cg_m, curved=not setup.frame.straight,
                      origin_offset=net.lane_centres_y[origin])
