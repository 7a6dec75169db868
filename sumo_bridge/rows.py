"""One row of ``timeseries.parquet`` per SUMO step: the truck, the policy, the observation.

The columns are described in :data:`sumo_bridge.summary.TIMESERIES_COLUMNS`.
"""
from __future__ import annotations

import math
from typing import Any

__all__ = ["step_row"]

_NAN = math.nan


def _names(tag: str, role: str) -> tuple[str, ...]:
    return tuple(f"{tag}_{role}_{what}" for what in ("id", "gap", "speed", "accel", "accel_trend"))


_LEADER = {tag: _names(tag, "leader") for tag in ("origin", "target")}
_FOLLOWER = {tag: _names(tag, "follower") for tag in ("origin", "target")}


def step_row(t: float, obs, policy: dict[str, Any], truck: dict[str, Any], measured_accel: dict[str, float],
             lanes: tuple[tuple[str, int], ...]) -> dict[str, Any]:
    """The row of the step that ends at ``t``.

    Parameters
    ----------
    t : float
        SUMO time at the end of the step [s].
    obs : stplan.traffic.Observation
        The observation at its start.
    policy : dict
        The policy's record of the step (``policy_mode`` and the decision's values).
    truck : dict
        The truck's columns (:meth:`sumo_bridge.drive.ModelDrive.columns`).
    measured_accel : dict
        SUMO's acceleration of each neighbour in the step [m/s^2] (the observation has the trend).
    lanes : tuple
        ``(("origin", lane), ("target", lane))``: the lanes whose leader and follower are recorded.
    """
    get = policy.get
    row: dict[str, Any] = {
        "time": t, "state": get("policy_mode", ""), **truck, "lane": obs.lane,
        "obs_x": obs.x, "obs_y": obs.y, "obs_speed": obs.speed, "obs_accel": obs.accel,
        "E_r": get("E_r", _NAN), "E_ra": get("E_ra", _NAN), "E_steer": get("E_steer", _NAN),
        "D_safe": get("D_safe", _NAN), "D_sp": get("D_sp", _NAN), "change": bool(get("change", False)),
        "brake_point_gap": get("brake_point_gap", _NAN), "start_gap_needed": get("start_gap_needed", _NAN),
        "progress": get("progress", _NAN), "braking": get("braking", _NAN)}
    for tag, lane in lanes:
        for role, nb in ((_LEADER[tag], obs.leader(lane)), (_FOLLOWER[tag], obs.follower(lane))):
            row[role[0]] = nb.id
            row[role[1]] = nb.gap if nb.present else _NAN
            row[role[2]] = nb.speed
            row[role[3]] = measured_accel.get(nb.id, _NAN)
            row[role[4]] = nb.accel
    row["min_gap"] = obs.min_gap if math.isfinite(obs.min_gap) else _NAN
    row["ttc"] = obs.min_ttc if math.isfinite(obs.min_ttc) else _NAN
    row["ttc_id"], row["ttc_role"] = obs.min_ttc_id, obs.min_ttc_role
    row["drac"] = obs.max_drac
    row["n_neighbours"] = obs.n_vehicles
    return row
