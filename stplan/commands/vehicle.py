"""``stplan vehicle``: the tractor-semitrailer roll model from the command line.

* ``stplan vehicle srt --load 40 [--json]``: static rollover threshold by a slow steer ramp;
* ``stplan vehicle lane-change --path bspline|sigmoid|quintic --mu 0.6 --load 40 --speed 100
  [--ratio R] --out DIR``: one closed-loop lane change on an empty road, written atomically as
  ``timeseries.parquet``, ``metrics.json`` and ``lane_change.png``;
* ``stplan vehicle brake --speed-kmh 100 --mu 0.5 --load 40 [--lock trailer|drive|none] [--json]``: a
  straight-line stop simulated with the model (distance, MFDD, peak deceleration);
* ``stplan vehicle frf --load 40 --speed 88 [--plot FILE] [--json]``: rearward amplification
  and LTR per g against steering frequency from the model's linearisation, with the roll
  mode's frequency and damping ratio.

``--payload-cg M`` (srt, lane-change, frf): height of the payload's CG above the ground [m],
within the cargo box (1.25-2.60 m); without it the default payload rule applies (300 kg/m^3
filled from the floor, capped at the roof: 2.60 m at 40 t, 2.10 m at 20 t).
"""
from __future__ import annotations

import dataclasses
import json
import sys

import click
import numpy as np

from stplan.commands._options import in_limit, in_range, overwrite_option, through_link
from stplan.errors import InputError
from stplan.limits import MU, PAYLOAD, TRUCK_SPEED
from stplan.outdir import check_out_dir
from stplan.vehicle.params import payload_cg_range
from stplan.units import G, kmh_to_mps, t_to_kg


_CG_LO, _CG_HI = payload_cg_range()


def payload_cg_option(f):
    """The ``--payload-cg`` option (payload CG height above ground, metres)."""
    return click.option(
        "--payload-cg", "payload_cg", type=float, default=None, callback=in_range(_CG_LO, _CG_HI, lo_open=True),
        help=f"Payload CG height above the ground [m], in ({_CG_LO:g}, {_CG_HI:g}] (a homogeneous load on the cargo "
             "floor); default: 300 kg/m^3 filled from the floor, capped at the roof (2.60 m at 40 t, 2.10 m at 20 t).")(f)


@click.group("vehicle")
def cli():
    """Tractor-semitrailer yaw-roll model (3-axle tractor + 2-axle semitrailer)."""


@cli.command("srt")
@click.option("--load", "load_t", type=float, required=True, callback=in_limit(PAYLOAD), help=f"Semitrailer payload, in {PAYLOAD.text()}.")
@click.option("--speed", "speed_kmh", type=float, default=80.0, show_default=True, callback=in_limit(TRUCK_SPEED), help=f"Ramp speed, in {TRUCK_SPEED.text()}.")
@click.option("--ramp", "ramp_deg_s", type=float, default=0.25, show_default=True, callback=in_range(0.01, 5.0), help="Road-wheel ramp rate [deg/s].")
@click.option("--mu", type=float, default=1.0, show_default=True, callback=in_limit(MU), help=f"Road friction, in {MU.text()} (1.0 so that friction does not limit the test).")
@payload_cg_option
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
def srt(load_t, speed_kmh, ramp_deg_s, mu, payload_cg, as_json):
    """Static rollover threshold by a slow steer ramp (docs/roll_model.md#validation).

    The road-wheel angle rises slowly at constant speed until the combination rolls over.
    Values (lateral acceleration of the combination = mass-weighted mean of the two units'
    sprung-mass-CG lateral accelerations, in g):
    srt_g = largest a_y reached before rollover (the SRT; srt_ur_g the same by u*r of the
    tractor; if rolled_over is false the
    threshold lies above it and limited_by says what stopped the test); first_lift_g = a_y at
    the first wheel lift (|LTR| of an axle >= 0.99) and first_lift_axle which one;
    tractor_g / trailer_g = a_y at the first wheel lift on that unit; tractor_unit_g /
    trailer_unit_g = a_y at which all wheels of that unit on one side have lifted (null if
    that did not happen before the end); ltr_per_g = LTR_total / a_y at 0.1 g.
    """
    from stplan.vehicle.srt import static_rollover_threshold

    res = static_rollover_threshold(t_to_kg(load_t), speed=kmh_to_mps(speed_kmh), ramp_deg_s=ramp_deg_s, mu=mu,
                                    payload_cg_m=payload_cg)
    if as_json:
        click.echo(json.dumps(res))
        return

    def g(v):
        return "-" if v is None else f"{v:.3f} g"

    cg = "" if res["payload_cg_m"] is None else f", payload CG {res['payload_cg_m']:.2f} m"
    click.echo(f"payload {load_t:g} t{cg}, {speed_kmh:g} km/h, ramp {ramp_deg_s:g} deg/s, mu {mu:g}")
    click.echo(f"  SRT (max a_y before rollover)  {g(res['srt_g'])}{'' if res['rolled_over'] else '  (no rollover: limited by ' + res['limited_by'] + ')'}"
               f"   [u*r: {g(res['srt_ur_g'])}]")
    click.echo(f"  first wheel lift               {g(res['first_lift_g'])} ({res['first_lift_axle'] or '-'})")
    click.echo(f"  first lift on the trailer      {g(res['trailer_g'])}   (whole unit {g(res['trailer_unit_g'])})")
    click.echo(f"  first lift on the tractor      {g(res['tractor_g'])}   (whole unit {g(res['tractor_unit_g'])})")
    if res["ltr_per_g"] is not None:
        click.echo(f"  LTR_total per g at 0.1 g       {res['ltr_per_g']:.2f}")


def _bspline_path(ratio, mu, speed, payload_kg, boundary, cluster_path=None, payload_cg=None):
    from stplan.cluster import load_cluster

    cluster = load_cluster(cluster_path)
    if ratio is not None:
        i = cluster.nearest(ratio)
        return cluster.path(i), {"source": "cluster", "index": int(i), "ratio": float(cluster.ratios[i])}
    from stplan.boundaries import default_boundary_name, make_boundary
    from stplan.planner import Planner

    name = boundary or default_boundary_name()
    bnd = name
    if payload_cg is not None:
        if name == "surrogate":
            raise InputError("--payload-cg: the surrogate boundary was trained with the default payload CG only; "
                             "use --boundary physics (or --ratio)")
        if name == "physics":
            bnd = make_boundary("physics", payload_cg_m=payload_cg)
    elif name == "surrogate":  # as in plan and simulate: outside its training ranges the physics boundary judges
        bnd = make_boundary("surrogate", fallback=make_boundary("physics"))
    plan = Planner(cluster=cluster, boundary=bnd).plan(mu, speed, payload_kg)
    if plan.chosen is not None:
        i = int(plan.chosen)
        how = "planner choice"
    else:
        upper = np.array([c.ltr_upper for c in plan.candidates], dtype=float)
        i = int(np.nanargmin(upper)) if np.isfinite(upper).any() else 0
        how = "no feasible candidate: lowest LTR estimate"
        click.echo(f"warning: the planner ({plan.boundary or name} boundary) found no feasible path; using candidate {i} ({how})",
                   err=True)
    return cluster.path(i), {"source": how, "boundary": plan.boundary, "index": i, "ratio": float(cluster.ratios[i])}


def _baseline_path(kind, speed):
    try:
        from stplan import baselines
    except ImportError as exc:  # written by another part of the project
        raise InputError(f"baseline paths are not available: {exc}") from None
    fn = getattr(baselines, f"{kind}_path", None)
    if fn is None:
        raise InputError(f"stplan.baselines has no {kind}_path()")
    try:
        path = fn(speed=speed)
    except TypeError:
        path = fn()
    return path, {"source": f"stplan.baselines.{kind}_path", **{k: v for k, v in dict(path.params).items() if isinstance(v, (int, float, str))}}


def _plot(png_path, path, df, metrics, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = df["station"].to_numpy()
    fig, axes = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    ax = axes[0]
    xs = np.linspace(min(float(np.nanmin(d)), float(path.x[0])), max(float(np.nanmax(d)), float(path.x[-1])), 600)
    ax.plot(xs, path.y_at(xs), "k--", lw=1.2, label="planned (rear axle)")
    ax.plot(df["x_rear"], df["y_rear"], lw=1.2, label="tractor rear axle")
    ax.plot(df["x_trailer"], df["y_trailer"], lw=1.0, label="trailer tandem")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title, fontsize=10)
    ax = axes[1]
    for name, lab in (("ltr_total", "total"), ("ltr_tractor", "tractor"), ("ltr_trailer", "trailer"), ("ltr_trailer2", "rear axle")):
        ax.plot(d, np.abs(df[name]), lw=1.0, label=lab)
    ax.axhline(0.9, color="r", lw=0.8, ls=":")
    ax.set_ylabel("|LTR| [-]")
    ax.set_ylim(0, 1.05)
    ax.legend(loc="best", fontsize=8)
    axes[2].plot(d, np.degrees(df["steer_wheel"]), lw=1.0)
    axes[2].set_ylabel("steering wheel [deg]")
    axes[3].plot(d, np.degrees(df["yaw_rate"]), lw=1.0, label="tractor")
    axes[3].plot(d, np.degrees(df["yaw_rate_trailer"]), lw=1.0, label="trailer")
    axes[3].set_ylabel("yaw rate [deg/s]")
    axes[3].legend(loc="best", fontsize=8)
    axes[4].plot(d, df["ay_tractor"] / G, lw=1.0, label="tractor")
    axes[4].plot(d, df["ay_trailer"] / G, lw=1.0, label="trailer")
    axes[4].set_ylabel("a_y [g]")
    axes[4].set_xlabel("distance of the tractor rear axle along the road [m]")
    axes[4].legend(loc="best", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


@cli.command("lane-change")
@click.option("--path", "kind", type=click.Choice(["bspline", "sigmoid", "quintic"]), required=True, help="Lane-change path.")
@click.option("--mu", type=float, required=True, callback=in_limit(MU), help=f"Road friction coefficient, in {MU.text()}.")
@click.option("--load", "load_t", type=float, required=True, callback=in_limit(PAYLOAD), help=f"Semitrailer payload, in {PAYLOAD.text()}.")
@click.option("--speed", "speed_kmh", type=float, required=True, callback=in_limit(TRUCK_SPEED), help=f"Speed, in {TRUCK_SPEED.text()}.")
@click.option("--ratio", type=float, default=None, help="bspline: use the cluster path of the weight ratio w2/w1 nearest R (default: the planner's choice).")
@click.option("--boundary", type=click.Choice(["surrogate", "physics", "unconstrained"]), default=None, help="bspline without --ratio: the planner's boundary (default: the planner's default).")
@click.option("--cluster", "cluster_path", type=click.Path(exists=True, file_okay=False), default=None, help="bspline: path-cluster folder (default: the shipped one).")
@click.option("--out", "out_dir", callback=through_link, type=click.Path(file_okay=False), required=True,
              help="Output folder: new or empty, or an earlier lane-change folder with --overwrite.")
@overwrite_option
@payload_cg_option
@click.option("--json", "as_json", is_flag=True, help="Print metrics.json on stdout.")
def lane_change(kind, mu, load_t, speed_kmh, ratio, boundary, cluster_path, out_dir, overwrite, payload_cg, as_json):
    """One closed-loop lane change on an empty road with the default preview driver.

    Writes OUT/timeseries.parquet (SI units; station = rear-axle x along the road),
    OUT/metrics.json (the paper's table 5-8 metrics over the lane-change window:
    avg_curvature of the planned path [1/m] (x-average; avg_curvature_u the B-spline's
    u-average, the PSO fitness term), ltr_max (largest of tractor, trailer and whole vehicle:
    the boundary's figure) beside ltr_total_max (whole vehicle, paper eq 17), avg_steer_deg
    [steering wheel], avg_yaw_rate_deg_s, avg_lat_acc_g, plus max_cross_track_m, wheel_lift, ...) and
    OUT/lane_change.png (path, LTR, steering, yaw rate and lateral acceleration against distance).
    """
    from pathlib import Path

    from stplan.io import atomic_dir, atomic_write_json
    from stplan.vehicle import DEFAULT_DRIVER, MODEL_HASH, make_params, params_hash, simulate_lane_changes
    from stplan.vehicle.metrics import lane_change_metrics

    speed = kmh_to_mps(speed_kmh)
    payload = t_to_kg(load_t)
    if kind != "bspline" and (ratio is not None or boundary is not None or cluster_path is not None):
        raise click.UsageError("--ratio, --boundary and --cluster apply to --path bspline only")
    check_out_dir(out_dir, "lane-change", overwrite=overwrite, inputs=[cluster_path])
    if kind == "bspline":
        path, origin = _bspline_path(ratio, mu, speed, payload, boundary, cluster_path, payload_cg)
    else:
        path, origin = _baseline_path(kind, speed)
    out = Path(out_dir)
    res = simulate_lane_changes([path], speed, mu, payload, payload_cg_m=payload_cg)
    metrics = lane_change_metrics(res, 0, path, speed)
    if metrics["status"] != "ok":  # ltr_max is 1 because the run ended (off its path, rolled over), not a unit's LTR
        metrics["ltr_bound_by"] = metrics["status"]
    params = make_params(payload, payload_cg_m=payload_cg)
    df = res.frame(0)
    doc = {
        "path": kind,
        "path_origin": origin,
        "path_length_m": float(path.length),
        "path_x_length_m": float(path.x_length),
        "conditions": {"mu": mu, "load_t": load_t, "speed_kmh": speed_kmh,
                       "payload_cg_m": float(params.payload_cg_m) if payload > 0 else None,
                       "payload_cg_source": "default rule" if payload_cg is None else "--payload-cg"},
        "metrics": metrics,
        "window": "tractor rear axle within [x_start - u*1 s, x_end + u*1 s] of the path",
        "driver": dataclasses.asdict(DEFAULT_DRIVER),
        "model_hash": MODEL_HASH,
        "params_hash": params_hash(params),
        # tandems above ~9.5 t per axle: parameters extrapolated (stplan.vehicle.params docstring)
        "outside_validated_range": bool(params.outside_validated_range),
        "dt_s": res.dt,
    }
    doc.update(metrics)
    with atomic_dir(out, overwrite=True, kind="lane-change") as tmp:  # check_out_dir said whether it may
        df.to_parquet(tmp / "timeseries.parquet", index=False)
        atomic_write_json(tmp / "metrics.json", doc)
        _plot(tmp / "lane_change.png", path, df, metrics,
              f"{kind}: mu {mu:g}, {load_t:g} t, {speed_kmh:g} km/h; LTR_max {metrics['ltr_max']:.3f} ({metrics['ltr_bound_by']})")
    if as_json:
        click.echo(json.dumps(doc, indent=2, default=str))
    else:
        click.echo(
            f"{kind}: ltr_max {metrics['ltr_max']:.3f} ({metrics['ltr_bound_by']}; whole vehicle {metrics['ltr_total_max']:.3f}), avg steer {metrics['avg_steer_deg']:.2f} deg, "
            f"avg yaw rate {metrics['avg_yaw_rate_deg_s']:.2f} deg/s, avg a_y {metrics['avg_lat_acc_g']:.3f} g, "
            f"max cross-track {metrics['max_cross_track_m']:.2f} m, wheel lift {metrics['wheel_lift']}, status {metrics['status']} -> {out}"
        )
        if metrics["status"] != "ok":
            print(f"warning: the run ended early ({res.reason[0]})", file=sys.stderr)


def _frf_plot(png_path, rep):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.asarray(rep["freq_hz"])
    fig, axes = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    axes[0].plot(f, rep["ra"], lw=1.5, label="RA (trailer / tractor a_y, sprung-mass CGs)")
    axes[0].set_ylabel("rearward amplification [-]")
    for key, lab in (("ltr_trailer_per_g", "trailer"), ("ltr_total_per_g", "whole vehicle"), ("ltr_tractor_per_g", "tractor")):
        axes[1].plot(f, rep[key], lw=1.5, label=lab)
    axes[1].set_ylabel("|LTR| per g of tractor a_y [1/g]")
    axes[1].set_xlabel("steering frequency [Hz]")
    rm = rep["roll_mode"]
    for ax in axes:
        ax.axvline(rm["freq_hz"], color="k", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    cg = "" if rep["payload_cg_m"] is None else f", payload CG {rep['payload_cg_m']:.2f} m"
    axes[0].set_title(f"{rep['payload_t']:g} t{cg}, {rep['speed_kmh']:g} km/h: roll mode {rm['freq_hz']:.2f} Hz, "
                      f"damping ratio {rm['damping']:.2f}", fontsize=10)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


@cli.command("frf")
@click.option("--load", "load_t", type=float, required=True, callback=in_limit(PAYLOAD), help=f"Semitrailer payload, in {PAYLOAD.text()}.")
@click.option("--speed", "speed_kmh", type=float, default=88.0, show_default=True, callback=in_limit(TRUCK_SPEED), help=f"Speed, in {TRUCK_SPEED.text()}.")
@click.option("--fmin", type=float, default=0.1, show_default=True, callback=in_range(0.01, 5.0), help="Lowest frequency [Hz].")
@click.option("--fmax", type=float, default=1.0, show_default=True, callback=in_range(0.02, 10.0), help="Highest frequency [Hz].")
@click.option("--points", type=int, default=19, show_default=True, help="Number of frequencies (linear spacing), 2-1000.")
@payload_cg_option
@click.option("--plot", "plot_path", callback=through_link, type=click.Path(dir_okay=False), default=None, help="Write a figure (PNG) of RA and LTR per g.")
@overwrite_option
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
def frf(load_t, speed_kmh, fmin, fmax, points, payload_cg, plot_path, overwrite, as_json):
    """Rearward amplification and LTR per g against steering frequency (linearised model).

    From the model's own linearisation about straight running (road-wheel angle in):
    RA = |a_y trailer| / |a_y tractor| at the sprung-mass CGs, and |LTR| per g of tractor
    lateral acceleration for the trailer, the whole vehicle and the tractor; plus the roll
    mode (the mode with the largest trailer load transfer per g of tractor a_y) with its
    frequency and damping ratio. Small-amplitude figures: wheel lift and tyre saturation are
    not in them.
    """
    from stplan.io import atomic_path
    from stplan.vehicle.linear import frf_report

    if fmax <= fmin:
        raise InputError(f"--fmax ({fmax:g}) must be above --fmin ({fmin:g})")
    if not 2 <= points <= 1000:
        raise InputError(f"--points must be within 2-1000, got {points}")
    if plot_path is not None:
        from stplan.outdir import check_out_file

        check_out_file(plot_path, overwrite=overwrite, option="--plot", what="figure file")
    rep = frf_report(t_to_kg(load_t), kmh_to_mps(speed_kmh), np.linspace(fmin, fmax, points), payload_cg_m=payload_cg)
    if plot_path is not None:
        with atomic_path(plot_path) as tmp:
            _frf_plot(tmp, rep)
    if as_json:
        click.echo(json.dumps(rep))
        return
    rm = rep["roll_mode"]
    cg = "" if rep["payload_cg_m"] is None else f", payload CG {rep['payload_cg_m']:.2f} m"
    click.echo(f"payload {load_t:g} t{cg}, {speed_kmh:g} km/h: roll mode {rm['freq_hz']:.3f} Hz, damping ratio {rm['damping']:.3f}")
    click.echo(f"steady state: LTR per g trailer {rep['steady']['ltr_trailer_per_g']:.2f}, whole vehicle "
               f"{rep['steady']['ltr_total_per_g']:.2f}, tractor {rep['steady']['ltr_tractor_per_g']:.2f}")
    click.echo("  f [Hz]     RA   LTR/g trailer   whole   tractor")
    for i, f in enumerate(rep["freq_hz"]):
        click.echo(f"  {f:6.3f}  {rep['ra'][i]:5.3f}   {rep['ltr_trailer_per_g'][i]:13.2f}  {rep['ltr_total_per_g'][i]:6.2f}"
                   f"  {rep['ltr_tractor_per_g'][i]:8.2f}")
    if plot_path is not None:
        click.echo(f"figure -> {plot_path}")


@cli.command("brake")
@click.option("--speed-kmh", "speed_kmh", type=float, default=100.0, show_default=True, callback=in_limit(TRUCK_SPEED),
              help=f"Initial speed, in {TRUCK_SPEED.text()}.")
@click.option("--mu", type=float, required=True, callback=in_limit(MU), help=f"Road friction, in {MU.text()}.")
@click.option("--load", "load_t", type=float, required=True, callback=in_limit(PAYLOAD), help=f"Semitrailer payload, in {PAYLOAD.text()}.")
@click.option("--lock", type=click.Choice(["none", "trailer", "drive", "steer", "all"]), default="none", show_default=True,
              help="Axles without ABS (their wheels can lock); none = ABS on every axle.")
@click.option("--decel", "decel", type=float, default=None, callback=in_range(0.1, 15.0),
              help="Brake demand [m/s^2]; default: full pressure.")
@click.option("--reaction", "reaction_s", type=float, default=0.0, show_default=True, callback=in_range(0.0, 10.0),
              help="Time at steady speed before the brakes are applied [s].")
@payload_cg_option
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
def brake(speed_kmh, mu, load_t, lock, decel, reaction_s, payload_cg, as_json):
    """Straight-line stop simulated with the roll model (docs/roll_model.md#longitudinal-dynamics-and-braking).

    Air-brake lag, brake balance in proportion to the static axle loads, pitch load transfer,
    ABS (or locking axles with --lock) and the road friction. distance_m / time_s: from the
    start (reaction included) to standstill; mean_decel: MFDD (UN R13, 0.8 v0 -> 0.1 v0);
    peak_decel: largest deceleration of the tractor; lag_distance_m: distance beyond
    v0^2 / (2 mean_decel).
    """
    from stplan.vehicle.braking import straight_stop

    r = straight_stop(kmh_to_mps(speed_kmh), mu, t_to_kg(load_t), payload_cg, lock=lock, decel_demand=decel,
                      reaction_s=reaction_s)
    doc = dataclasses.asdict(r)
    doc.update({"speed_kmh": speed_kmh, "load_t": load_t, "mean_decel_g": r.mean_decel / G,
                "peak_decel_g": r.peak_decel / G, "mean_decel_per_mu_g": r.mean_decel / (mu * G),
                "max_articulation_deg": float(np.degrees(r.max_articulation))})
    if as_json:
        click.echo(json.dumps(doc))
        return
    click.echo(f"stop from {speed_kmh:g} km/h, mu {mu:g}, {load_t:g} t, lock {lock}: {r.distance_m:.1f} m in {r.time_s:.2f} s "
               f"(status {r.status})")
    click.echo(f"  mean decel (MFDD) {r.mean_decel:.2f} m/s^2 = {r.mean_decel / G:.3f} g = {r.mean_decel / (mu * G):.2f} mu g; "
               f"peak {r.peak_decel:.2f} m/s^2; lag/reaction distance {r.lag_distance_m:.1f} m; "
               f"max articulation {np.degrees(r.max_articulation):.1f} deg")
