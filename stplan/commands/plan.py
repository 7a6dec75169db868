"""``stplan plan``: plan one lane change and print every candidate and the choice."""
from __future__ import annotations

import json
import math

import click

from stplan.commands._options import in_limit
from stplan.limits import MU, PAYLOAD, PAYLOAD_CG, TRUCK_SPEED
from stplan.units import kmh_to_mps, t_to_kg


#: the largest cost weight: weights are relative (only their ratios choose a candidate), and a
#: weight near the float limit overflowed the total cost to inf (numpy's overflow warning)
MAX_WEIGHT = 1e6


def _weight(ctx, param, value):
    if value is not None and not (math.isfinite(value) and 0.0 <= value <= MAX_WEIGHT):
        raise click.BadParameter(f"must be in [0, {MAX_WEIGHT:g}] (the weights are relative), got {value:g}", param=param)
    return value


def _boundary(name: str | None, payload_cg_m: float | None):
    """The boundary to plan with, as in a simulation: the surrogate hands conditions outside its training
    ranges to the physics boundary; a payload CG other than the default rule is the surrogate's when it
    has the CG among its inputs (artefact format 4), else the physics boundary's."""
    from stplan.boundaries import default_boundary_name, make_boundary
    from stplan.errors import InputError

    if payload_cg_m is not None:
        if name == "surrogate" or (name is None and default_boundary_name() == "surrogate"):
            made = make_boundary("surrogate", fallback=make_boundary("physics", payload_cg_m=payload_cg_m),
                                 payload_cg_m=payload_cg_m)
            if made.takes_cg:
                return made
            if name == "surrogate":
                raise InputError("--payload-cg: this surrogate knows only the default payload CG (it has no CG input); "
                                 "use --boundary physics (the default with --payload-cg)")
        if name in (None, "physics"):
            return make_boundary("physics", payload_cg_m=payload_cg_m)
        return make_boundary(name)
    name = name or default_boundary_name()
    return make_boundary(name, fallback=make_boundary("physics")) if name == "surrogate" else make_boundary(name)


@click.command("plan")
@click.option("--mu", type=float, required=True, callback=in_limit(MU), help=f"Road friction coefficient, in {MU.text()}.")
@click.option("--load", "load_t", type=float, required=True, callback=in_limit(PAYLOAD), help=f"Semitrailer payload, in {PAYLOAD.text()}.")
@click.option("--speed", "speed_kmh", type=float, required=True, callback=in_limit(TRUCK_SPEED), help=f"Truck speed, in {TRUCK_SPEED.text()}.")
@click.option("--payload-cg", "payload_cg_m", type=float, default=None, callback=in_limit(PAYLOAD_CG),
              help=f"Height of the payload's CG above the ground [m], in {PAYLOAD_CG.text()} (default: the payload rule of "
                   "docs/roll_model.md). A surrogate with the CG input (format 4) plans it; one without (the shipped "
                   "format 3) knows the default rule only, and another CG is planned on the physics boundary.")
@click.option("--boundary", type=click.Choice(["surrogate", "physics", "unconstrained"]), default=None, help="Roll-stability boundary (default: surrogate when a trained surrogate is available, else unconstrained; with --payload-cg, physics unless the surrogate has the CG input).")
@click.option("--direction", type=click.Choice(["left", "right"]), default="left", show_default=True, help="Target lane side.")
@click.option("--cluster", "cluster_path", type=click.Path(exists=True, file_okay=False), default=None, help="Path-cluster folder (default: the shipped one).")
@click.option("--w-comfort", type=float, default=1.0, show_default=True, callback=_weight, help="Weight of the normalised comfort (jerk) term.")
@click.option("--w-speed", type=float, default=1.0, show_default=True, callback=_weight, help="Weight of the normalised speed-keeping term.")
@click.option("--w-offset", type=float, default=1.0, show_default=True, callback=_weight, help="Weight of the normalised lateral-offset term.")
@click.option("--w-efficiency", type=float, default=1.0, show_default=True, callback=_weight, help="Weight of the normalised duration term.")
@click.option("--curve-radius", "curve_radius_m", type=click.FloatRange(min=50.0), default=None,
              help="Radius of the road's curve at the change [m] (default: a straight road).")
@click.option("--curve", "curve_direction", type=click.Choice(["left", "right"]), default="left", show_default=True,
              help="Side the road turns to (with --curve-radius); a change to the same side is to the inside of the curve.")
@click.option("--fixed-speed", is_flag=True, help="Plan at SPEED only; by default, when nothing is feasible there, the highest feasible lower speed is planned.")
@click.option("--json", "as_json", is_flag=True, help="Print the plan as JSON.")
def cli(mu, load_t, speed_kmh, payload_cg_m, boundary, direction, cluster_path, w_comfort, w_speed, w_offset,
        w_efficiency, curve_radius_m, curve_direction, fixed_speed, as_json):
    """Plan a lane change for friction MU, payload LOAD and speed SPEED.

    Every candidate of the path cluster gets a roll-stability verdict (LTR_max < 0.9)
    and the four cost terms of the paper's eq 29-32 (normalised over the feasible
    candidates); the feasible candidate with the lowest total cost is chosen. When no
    candidate is feasible at SPEED, the plan is made at the highest lower speed at which
    one is (speed as part of the plan; docs/road.md), unless --fixed-speed.
    """
    from stplan.cluster import load_cluster
    from stplan.cost import CostWeights
    from stplan.errors import InputError
    from stplan.planner import Planner

    try:
        weights = CostWeights(w_comfort, w_speed, w_offset, w_efficiency)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    cluster = load_cluster(cluster_path)
    made = _boundary(boundary, payload_cg_m)
    planner = Planner(cluster=cluster, boundary=made, weights=weights)
    base = abs(planner.paths[0].lateral_offset)
    kappa = 0.0 if curve_radius_m is None else (1.0 if curve_direction == "left" else -1.0) / curve_radius_m
    run = planner.plan if fixed_speed else planner.plan_speed
    result = run(mu, kmh_to_mps(speed_kmh), t_to_kg(load_t), lateral_offset=base if direction == "left" else -base, road_curvature=kappa)
    if as_json:
        click.echo(json.dumps(result.to_dict(), indent=2))
        return
    road = "straight road" if kappa == 0.0 else f"{curve_direction} curve R {curve_radius_m:g} m ({'inside' if curve_direction == direction else 'outside'})"
    click.echo(f"boundary: {result.boundary} (LTR_max threshold {result.threshold})   mu {mu}  payload {load_t} t  speed {speed_kmh} km/h  to the {direction}  {road}")
    if result.speed_choice is not None and result.speed_choice.reason != "feasible":
        click.echo(f"speed: {result.speed_choice.describe()}")
    click.echo(f"{'#':>3} {'ratio':>8} {'k1 m':>6} {'k2 m':>6} {'x-len m':>8} {'mean|k| 1/m':>11} {'LTR_max':>8} {'bound':>7} {'p_fail':>7} {'ok':>3} {'comfort':>8} {'speed':>6} {'offset':>6} {'effic.':>6} {'J':>6}")
    for c in result.candidates:
        ltr = "-" if c.ltr_max != c.ltr_max else f"{c.ltr_max:.3f}"
        up = "-" if c.ltr_upper != c.ltr_upper else f"{c.ltr_upper:.3f}"
        pf = "-" if c.failure_probability != c.failure_probability else f"{c.failure_probability:.3f}"
        mark = "<-" if c.index == result.chosen else ("rejected by the roll model" if c.check is not None and not c.check.ok else "")
        cost = c.cost
        click.echo(
            f"{c.index:>3} {c.ratio:>8.0f} {c.k1:>6.2f} {c.k2:>6.2f} {c.x_length:>8.2f} {c.mean_curvature:>11.5f} {ltr:>8} {up:>7} {pf:>7} {'y' if c.feasible else 'n':>3} "
            f"{cost['comfort']:>8.3f} {cost['speed']:>6.3f} {cost['offset']:>6.3f} {cost['efficiency']:>6.3f} {cost['total']:>6.3f} {mark}"
        )
    if result.chosen is None:
        click.echo("no feasible candidate: the lane change should be postponed")
    else:
        c = result.candidates[result.chosen]
        click.echo(f"chosen: #{c.index} ratio {c.ratio:.0f} (k1 {c.k1:.2f} m, k2 {c.k2:.2f} m, {c.x_length:.1f} m long) "
                   f"at {result.speed * 3.6:.1f} km/h")
    _check_line(result, planner.checker)


def _check_line(result, checker) -> None:
    """What the plan-level check (stplan.plancheck) did: the chosen candidate driven in the roll model."""
    if checker is None:
        return
    if result.checked_by is None:  # outside the surrogate's domain its physics fallback judged every candidate
        click.echo(f"plan check: none needed (the {result.boundary} boundary judged every candidate)")
        return
    st = checker.stats()
    rejected = [c for c in result.checks if not c.ok]
    txt = ", ".join(f"#{c.index} {c.status} LTR_max {c.ltr_max:.3f}" for c in rejected)
    chosen = next((c for c in result.checks if c.ok), None)
    head = ("no feasible candidate to check" if not result.checks else "no candidate passed" if chosen is None else
            f"#{chosen.index} driven in the roll model at the plan's conditions: LTR_max {chosen.ltr_max:.3f}, {chosen.status}")
    click.echo(f"plan check: {head}" + (f"; rejected there: {txt}" if txt else "") +
               f" ({st['checks']} checks over the speed search, {1e3 * st['seconds']:.0f} ms)")
