"""``stplan stability``: LTR dataset, surrogate training and evaluation.

    stplan stability dataset --out data/ltr.parquet            # the grid at 5 road curvatures + off-grid runs
    stplan stability train --data data/ltr.parquet --out model  # Transformer + conformal q + failure threshold
    stplan stability evaluate [--model DIR] [--json] [--plan-conditions N]   # table 3, per curvature, baselines, plan level
"""
from __future__ import annotations

import json
import sys
import warnings
from contextlib import contextmanager
from pathlib import Path

import click

from stplan.commands._options import no_progress_option, overwrite_option, through_link
from stplan.errors import InputError
from stplan.outdir import check_out_dir, check_out_file
from stplan.stability.dataset import DEFAULT_DESIGN


def _is_dataset_file(path: Path) -> bool:
    """An existing file is a dataset of ``stplan stability dataset`` (its metadata JSON says so)."""
    meta = path.with_suffix(".json")
    try:
        return json.loads(meta.read_text(encoding="utf-8")).get("kind") == "stplan-ltr-dataset"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        return False


@contextmanager
def _warnings_to_stderr():
    """Show library warnings (roll-model hash mismatch, ...) as one ``warning:`` line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        finally:
            seen = set()
            for w in caught:
                msg = " ".join(str(w.message).split())
                if msg not in seen and not issubclass(w.category, (DeprecationWarning, FutureWarning)):
                    seen.add(msg)
                    click.echo(f"warning: {msg}", err=True)


def _parse_grid(text: str) -> tuple[int, int, int]:
    if text.strip().lower() == "none":  # off-grid designs only (a calibration set: stplan stability calibrate)
        return (0, 0, 0)
    try:
        parts = tuple(int(p) for p in text.lower().split("x"))
    except ValueError:
        parts = ()
    if len(parts) != 3 or min(parts) < 1:
        raise click.BadParameter(f"expected MUxSPEEDxPAYLOAD levels such as 4x4x4 (or none), got {text!r}", param_hint="--size")
    return parts  # type: ignore[return-value]


def _floats(text: str) -> tuple[float, ...] | None:
    """``none`` -> (); comma-separated numbers -> their tuple; anything else -> None."""
    if text.strip().lower() == "none":
        return ()
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        return None


def _parse_bins(text: str) -> tuple[float, ...]:
    """``none`` or increasing comma-separated bin edges of the estimate f in (0, 1)."""
    edges = _floats(text)
    if edges == ():
        return ()
    if not edges or any(not 0.0 < e < 1.0 for e in edges) or any(b <= a for a, b in zip(edges, edges[1:])):
        raise click.BadParameter(f"expected increasing edges in (0, 1) such as 0.7,0.8,0.85,0.9 (or none), got {text!r}",
                                 param_hint="--bins")
    return edges


def _parse_pair(text: str, option: str) -> tuple[float, ...]:
    """``none`` or ``LO,HI`` (two increasing numbers) of a range option."""
    pair = _floats(text)
    if pair == ():
        return ()
    if pair is None or len(pair) != 2 or not pair[0] <= pair[1]:
        raise click.BadParameter(f"expected LO,HI with LO <= HI (or none), got {text!r}", param_hint=option)
    return pair


@click.group("stability")
def cli():
    """LTR dataset, Transformer surrogate training and evaluation (paper section 4)."""


@cli.command("dataset")
@click.option("--out", "out", required=True, callback=through_link, type=click.Path(dir_okay=False), help="Parquet file to write (metadata JSON beside it).")
@click.option("--size", default="4x4x4", show_default=True, help="Grid levels mu x speed x payload (times the 5 road curvatures and the cluster's ratios); none: no grid.")
@click.option("--heldout", "n_heldout", default=DEFAULT_DESIGN.n_heldout, show_default=True, type=click.IntRange(0, 100_000), help="Off-grid Latin-hypercube runs for evaluation.")
@click.option("--calib", "n_calib", default=DEFAULT_DESIGN.n_calib, show_default=True, type=click.IntRange(0, 100_000), help="Off-grid Latin-hypercube runs for the conformal bound and the failure threshold.")
@click.option("--train", "n_train", default=DEFAULT_DESIGN.n_train, show_default=True, type=click.IntRange(0, 100_000), help="Off-grid Latin-hypercube runs added to the training pool.")
@click.option("--verdict", "n_verdict", default=DEFAULT_DESIGN.n_verdict, show_default=True, type=click.IntRange(0, 10_000), help="Off-grid conditions run with every cluster ratio (verdict agreement).")
@click.option("--straight-share", default=DEFAULT_DESIGN.straight_share, show_default=True, type=click.FloatRange(0, 1),
              help="Share of the off-grid runs on the straight road; the rest draw the road curvature in +-1/R (--min-radius).")
@click.option("--payload-cg", "payload_cg", default="none", show_default=True, callback=lambda c, p, v: _parse_pair(v, "--payload-cg"),
              help="LO,HI: the off-grid runs draw the payload's CG height in [LO, HI] m (within (1.25, 2.6]) and the "
                   "dataset gets the payload_cg_m input (a seven-feature surrogate); none: the default rule.")
@click.option("--speed-kmh", "speed_kmh", default="50,110", show_default=True, callback=lambda c, p, v: _parse_pair(v, "--speed-kmh"),
              help="LO,HI: the speed range of every run [km/h].")
@click.option("--min-radius", "min_radius", default=500.0, show_default=True, type=click.FloatRange(150.0, 1e6),
              help="Smallest road radius of the off-grid runs [m] (their curvature spans +-1/R).")
@click.option("--lateral-accel-max", "lat_max", default=0.0, show_default=True, type=click.FloatRange(0.0, 10.0),
              help="Largest v^2/R of an off-grid run [m/s^2]: tight curves are sampled at the speeds they can be driven at; 0: no cap.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the Latin hypercubes.")
@click.option("--cluster", "cluster_dir", default=None, type=click.Path(exists=True), help="Path-cluster folder (default: shipped).")
@click.option("--chunk", default=256, show_default=True, type=click.IntRange(1, 100_000), help="Runs per batched simulation call.")
@overwrite_option
@no_progress_option
def dataset_cmd(out, size, n_heldout, n_calib, n_train, n_verdict, straight_share, payload_cg, speed_kmh, min_radius, lat_max,
                seed, cluster_dir, chunk, overwrite, no_progress):
    """Simulate the LTR_max dataset with the embedded roll model, on straight and curved roads.

    The grid is run on the straight road and on curves of 1/800 and 1/600 1/m both ways; the
    off-grid runs draw the road curvature. Writes OUT (parquet) and its metadata OUT.json
    beside it; an existing dataset is replaced only with --overwrite, any other existing file never.
    """
    from stplan.cluster import load_cluster
    from stplan.stability.dataset import DatasetDesign, dataset_paths, generate_dataset, write_dataset

    design = DatasetDesign(grid=_parse_grid(size), n_heldout=n_heldout, n_calib=n_calib, n_train=n_train, n_verdict=n_verdict,
                           straight_share=straight_share, seed=seed, payload_cg_range_m=payload_cg,
                           speed_range_kmh=speed_kmh or DEFAULT_DESIGN.speed_range_kmh,
                           kappa_range=(-1.0 / min_radius, 1.0 / min_radius), lateral_accel_max=lat_max)
    pq, js = dataset_paths(out)
    for path in (pq, js):  # before 30 s of simulation, not after
        check_out_file(path, overwrite=overwrite, inputs=[cluster_dir], option="--out", is_own=_is_dataset_file)
    cluster = load_cluster(cluster_dir)
    df, meta = generate_dataset(cluster, design, chunk=chunk, progress=not no_progress)
    pq, js = write_dataset(df, meta, out)
    t = meta["timing"]
    click.echo(f"{len(df)} runs ({meta['n_grid']} grid; off-grid: {meta['n_train']} training, {meta['n_heldout']} held-out, {meta['n_calib']} calibration, {meta['n_verdict']} verdict) in {t['seconds']:.1f} s "
               f"({t['runs_per_second']:.0f} runs/s); rows per road {meta['road_curvature']['rows']}; "
               f"unsafe (LTR_max >= 0.9) {100 * meta['unsafe_share']:.1f} %; "
               f"status {meta['status_counts']}", err=True)
    click.echo(str(pq))


@cli.command("train")
@click.option("--data", "data", default=None, type=click.Path(), help="Dataset parquet (default: the shipped one).")
@click.option("--out", "out", default="surrogate", show_default=True, callback=through_link, type=click.Path(file_okay=False), help="Model directory to write.")
@click.option("--epochs", default=None, type=click.IntRange(1, 100_000), help="Epoch limit (default 5000, the paper's).")
@click.option("--seed", default=None, type=int, help="Seed of splits, initialisation and data order (default 0).")
@click.option("--lr", default=None, type=click.FloatRange(min=0, min_open=True), help="Initial learning rate (halved every 80 epochs).")
@click.option("--patience", default=None, type=click.IntRange(1, 100_000), help="Early-stopping patience [epochs].")
@click.option("--d-model", default=None, type=click.IntRange(2, 1024), help="Token width (default 32).")
@click.option("--ff", "dim_ff", default=None, type=click.IntRange(1, 8192), help="Hidden width of the feed-forward layers (default 64).")
@click.option("--heads", default=None, type=click.IntRange(1, 64), help="Attention heads (default 4).")
@click.option("--norm-first", is_flag=True, default=None, help="Pre-norm layers (default post-norm, the vanilla Transformer).")
@click.option("--batch-size", default=None, type=click.IntRange(1, 100_000), help="Mini-batch size (default 64).")
@click.option("--max-seconds", default=None, type=click.FloatRange(min=1), help="Wall-clock limit of the training loop.")
@click.option("--dtype", default=None, type=click.Choice(["float32", "float64"]),
              help="Training precision (default float32; float64 is slower and no less kernel-dependent, docs/stability.md).")
@click.option("--failure-weight", default=None, type=click.FloatRange(min=0), help="Weight of the failure head's cross-entropy beside the LTR_max MSE (default 0.3).")
@click.option("--early-stop", default=None, type=click.Choice(["mse", "loss"]),
              help="What early stopping watches on the validation rows: the LTR_max MSE (default) or the whole loss.")
@click.option("--alpha-failure", default=0.005, show_default=True, type=click.FloatRange(0, 1, min_open=True, max_open=True),
              help="Share of failed calibration runs the failure threshold may miss (0.005: recall 99.5 %).")
@click.option("--bins", default="none", show_default=True, callback=lambda c, p, v: _parse_bins(v),
              help="Edges of the bins of the estimate f for Mondrian conformal offsets, e.g. 0.7,0.8,0.85,0.9; none: one offset.")
@click.option("--no-copy-data", is_flag=True, help="Do not copy the dataset into the model directory.")
@overwrite_option
@no_progress_option
def train_cmd(data, out, epochs, seed, lr, patience, d_model, dim_ff, heads, norm_first, batch_size, max_seconds, dtype,
              failure_weight, early_stop, alpha_failure, bins, no_copy_data, overwrite, no_progress):
    """Train the Transformer surrogate (LTR_max and failure heads) and calibrate its two margins."""
    from dataclasses import replace

    from stplan.stability.artefact import default_model_dir, save_model
    from stplan.stability.dataset import read_dataset
    from stplan.stability.evaluate import format_report
    from stplan.stability.model import LTRTransformer, ModelConfig
    from stplan.stability.pipeline import train_surrogate
    from stplan.stability.train import TrainConfig

    data_path = Path(data) if data else default_model_dir() / "ltr_dataset.parquet"
    out = Path(out)
    check_out_dir(out, "surrogate", overwrite=overwrite, inputs=[data_path, data_path.with_suffix(".json")])
    df, meta = read_dataset(data_path)
    kw = {k: v for k, v in {"epochs": epochs, "seed": seed, "lr": lr, "patience": patience, "max_seconds": max_seconds,
                            "batch_size": batch_size, "dtype": dtype, "failure_weight": failure_weight,
                            "early_stop": early_stop}.items() if v is not None}
    config = replace(TrainConfig(), **kw)
    arch = {k: v for k, v in {"d_model": d_model, "dim_feedforward": dim_ff, "n_heads": heads,
                              "norm_first": norm_first or None}.items() if v is not None}
    try:
        model_config = replace(ModelConfig(), **arch)
        LTRTransformer(model_config)  # validates d_model / heads
    except ValueError as exc:
        raise InputError(str(exc)) from None
    with _warnings_to_stderr():
        model = train_surrogate(df, meta, model_config=model_config, config=config, progress=not no_progress,
                                alpha_failure=alpha_failure, bins=bins)
    extra = {}
    if not no_copy_data:
        extra = {"ltr_dataset.parquet": data_path}
        if data_path.with_suffix(".json").is_file():
            extra["ltr_dataset.json"] = data_path.with_suffix(".json")
    model.meta["dataset_file"] = "ltr_dataset.parquet" if extra else str(data_path)
    save_model(model, out, extra_files=extra, overwrite=True)
    t = model.meta["training"]
    click.echo(f"trained in {t['seconds']:.0f} s: best epoch {t['best_epoch']} of {t['epochs_run']} ({t['stopped_by']})", err=True)
    click.echo(format_report(model.meta["metrics"]), err=True)
    click.echo(str(out))


@cli.command("calibrate")
@click.option("--model", "model_dir", default=None, type=click.Path(), help="Model directory (default: the shipped model).")
@click.option("--data", "data", required=True, type=click.Path(), help="Dataset with a calib design (its heldout and verdict designs come along).")
@click.option("--out", "out", required=True, callback=through_link, type=click.Path(file_okay=False), help="Model directory to write (may be --model, with --overwrite).")
@click.option("--bins", default="none", show_default=True, callback=lambda c, p, v: _parse_bins(v),
              help="Edges of the bins of the estimate f for Mondrian offsets, e.g. 0.7,0.8,0.85,0.9; none: one offset.")
@overwrite_option
def calibrate_cmd(model_dir, data, out, bins, overwrite):
    """Recalibrate a trained surrogate's margins on a larger calibration set (the network unchanged).

    The conformal offsets (marginal and per bin of the estimate, Mondrian) and the failure
    threshold are computed anew from DATA's calib rows; DATA's heldout and verdict rows
    replace the model's for evaluation, its training pool is kept. Make DATA with
    `stplan stability dataset --size none --train 0 --calib N ...` (docs/stability.md#recalibration).
    """
    import tempfile

    from stplan.stability.artefact import default_model_dir, load_model, save_model
    from stplan.stability.dataset import read_dataset, write_dataset
    from stplan.stability.recalibrate import recalibrate

    src = Path(model_dir) if model_dir else default_model_dir()
    data_path, out = Path(data), Path(out)
    same = out.resolve() == src.resolve()
    check_out_dir(out, "surrogate", overwrite=overwrite, inputs=[] if same else [src, data_path])
    model = load_model(src)
    pool_file = src / model.meta.get("dataset_file", "ltr_dataset.parquet")
    pool_df, pool_meta = read_dataset(pool_file)
    new_df, new_meta = read_dataset(data_path)
    model.net  # noqa: B018 - the torch weights, read before the folder may be replaced
    with _warnings_to_stderr():
        model, df, meta = recalibrate(model, pool_df, pool_meta, new_df, new_meta, source=data_path.name, bins=bins)
    with tempfile.TemporaryDirectory() as tmp:
        pq, js = write_dataset(df, meta, Path(tmp) / "ltr_dataset.parquet")
        model.meta["dataset_file"] = "ltr_dataset.parquet"
        save_model(model, out, extra_files={"ltr_dataset.parquet": pq, "ltr_dataset.json": js}, overwrite=True)
    before, table = model.meta["recalibration"]["before"], model.meta["conformal"].get("bins", {})
    per_bin = (f", per bin of f (edges {table['edges']}) [{', '.join(f'{q:.4f}' for q in table['q'])}]"
               if table else "")
    click.echo(f"recalibrated on {model.meta['conformal']['n_calib']} calibration rows that did not fail and "
               f"{model.meta['failure']['n_calib']} that failed: q {before['q']:.4f} -> {model.q:.4f}{per_bin}; "
               f"failure threshold {before['failure_threshold']:.3g} -> {model.failure_threshold:.3g}", err=True)
    click.echo(str(out))


@cli.command("evaluate")
@click.option("--model", "model_dir", default=None, type=click.Path(), help="Model directory (default: the shipped model).")
@click.option("--data", "data", default=None, type=click.Path(), help="Dataset parquet (default: the one in the model directory).")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON on stdout.")
@click.option("--figure", default=None, callback=through_link, type=click.Path(dir_okay=False), help="Write the predicted-vs-true figure (PNG) here.")
@click.option("--no-baselines", is_flag=True, help="Skip the gradient-boosting and physics baselines.")
@click.option("--no-physics", is_flag=True, help="Skip only the physics baseline (needs the roll model and the cluster).")
@click.option("--plan-conditions", default=1000, show_default=True, type=click.IntRange(0, 100_000),
              help="Held-out conditions of the plan-level section (each planned with and without the plan check, "
                   "the chosen plans driven in the roll model; about 1 s each); 0 skips it.")
@click.option("--plan-table", default=None, callback=through_link, type=click.Path(dir_okay=False),
              help="Write the plan-level rows (one per condition) as parquet here.")
@overwrite_option
@no_progress_option
def evaluate_cmd(model_dir, data, as_json, figure, no_baselines, no_physics, plan_conditions, plan_table, overwrite,
                 no_progress):
    """Regression, failure head, conformal coverage, verdicts vs physics, paper table 3, per road curvature, timings, goals."""
    from stplan.stability.artefact import load_model
    from stplan.stability.dataset import read_dataset
    from stplan.stability.evaluate import evaluate_model, format_report, plot_predictions

    if figure:
        check_out_file(figure, overwrite=overwrite, inputs=[model_dir, data], option="--figure", what="figure file")
    if plan_table:
        if not plan_conditions:
            raise InputError("--plan-table needs --plan-conditions above 0")
        check_out_file(plan_table, overwrite=overwrite, inputs=[model_dir, data], option="--plan-table", what="table file")
    with _warnings_to_stderr():
        model = load_model(model_dir)
    if data is None:
        data = model.path / "ltr_dataset.parquet"
        if not data.is_file():
            raise InputError(f"model {model.path} carries no ltr_dataset.parquet: pass --data")
    df, _ = read_dataset(data)
    rep = evaluate_model(model, df, baselines=not no_baselines, physics=not (no_baselines or no_physics),
                         plan_conditions=plan_conditions, progress=not no_progress)
    rows = rep.get("plan_level", {}).pop("rows", None)
    if plan_table and rows is not None:
        from stplan.io import atomic_path

        with atomic_path(plan_table) as tmp:
            rows.to_parquet(tmp, index=False)
        click.echo(f"plan-level rows: {plan_table}", err=True)
    if figure:
        plot_predictions(model, df, figure)
        click.echo(f"figure: {figure}", err=True)
    if as_json:
        from stplan.io import to_jsonable

        click.echo(json.dumps(to_jsonable({k: v for k, v in rep.items() if k != "recorded"}), indent=2))
    else:
        click.echo(format_report(rep))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(cli())
