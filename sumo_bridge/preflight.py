"""Checks before a run folder is created: the output place, the artefacts, SUMO, the display.

A run that cannot succeed for a reason known before SUMO starts (a corrupted artefact named
in the scenario, ``--gui`` without a display, an output folder that is read-only or not the
command's) must not write a failed run folder, and must never replace a good one: it is a
one-line error (exit code 2) before anything is written. :func:`check_run` is what
:func:`sumo_bridge.run_scenario` calls first; batches call :func:`check_scenario` for every
distinct scenario of a sweep before the first run starts.
"""
from __future__ import annotations

import functools
import os
import sys
import warnings
from pathlib import Path

from stplan.errors import EnvironmentFault, InputError, SimulationError
from stplan.outdir import check_out_dir

from .scenario import Scenario

__all__ = ["check_run", "check_scenario", "check_artefacts", "check_sumo", "check_road", "run_inputs"]


def run_inputs(sc: Scenario) -> list[str]:
    """Files and folders a run reads: its scenario file and the artefacts it names."""
    return [p for p in (sc.source, sc.planner.cluster, sc.planner.surrogate) if p]


def _stamp(path: str) -> tuple:
    """Modification times of an artefact folder's files (so that a cached check sees a changed file)."""
    p = Path(path)
    files = sorted(p.iterdir()) if p.is_dir() else [p]
    return tuple((f.name, f.stat().st_mtime_ns, f.stat().st_size) for f in files if f.is_file())


@functools.lru_cache(maxsize=32)
def _cluster_ok(path: str, stamp: tuple) -> None:
    from stplan.cluster import load_cluster

    load_cluster(path or None)


@functools.lru_cache(maxsize=32)
def _surrogate_ok(path: str, stamp: tuple) -> None:
    from stplan.stability.artefact import load_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a roll-model mismatch is the run's warning, not an error
        load_model(path or None, check_hash=False)


def check_artefacts(sc: Scenario) -> None:
    """Load the path cluster and the surrogate the run will use; raise :class:`ArtefactError` if one is broken.

    The surrogate is checked when the run must use it: ``planner.boundary = "surrogate"``,
    or a surrogate the scenario names (unless a payload CG of its own sends ``auto`` to the
    physics boundary). With ``auto`` and no named surrogate the run falls back to the
    physics boundary by itself (and says so). An explicit surrogate boundary with a payload
    CG of the scenario's own is an :class:`InputError` (it knows only the default CG).
    """
    cfg = sc.planner
    if cfg.name not in ("stplan", "stplan-unconstrained"):
        return
    from stplan.cluster import SHIPPED_CLUSTER_DIR

    cluster = cfg.cluster or str(SHIPPED_CLUSTER_DIR)
    _cluster_ok(cfg.cluster, _stamp(cluster) if Path(cluster).exists() else ())
    if cfg.name != "stplan" or cfg.boundary == "physics":
        return
    custom_cg = bool(getattr(sc.ego, "payload_cg_m", 0.0))
    if cfg.boundary == "surrogate" and custom_cg:
        raise InputError("ego.payload_cg_m: the surrogate boundary knows only the default payload CG; "
                         "use planner.boundary = \"physics\" (or \"auto\")")
    if cfg.boundary == "surrogate" or (cfg.surrogate and not custom_cg):
        from stplan.stability.artefact import default_model_dir

        where = cfg.surrogate or str(default_model_dir())
        _surrogate_ok(cfg.surrogate, _stamp(where) if Path(where).exists() else ())


def _has_display() -> bool:
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def check_sumo(gui: bool = False) -> None:
    """SUMO is installed (libsumo, netconvert; sumo-gui and a display with ``gui``); else :class:`EnvironmentFault`."""
    from .network import sumo_binary

    try:
        import libsumo  # noqa: F401 - the import is the check
    except ImportError as exc:
        raise EnvironmentFault(f"SUMO is not installed: cannot import libsumo ({exc}); pip install eclipse-sumo") from None
    names = ("netconvert", "sumo-gui") if gui else ("netconvert",)
    for name in names:
        try:
            sumo_binary(name)
        except SimulationError as exc:
            raise EnvironmentFault(str(exc)) from None
    if gui and not _has_display():
        raise EnvironmentFault("--gui needs a display, but DISPLAY is not set (run without --gui, or under X11 / xvfb-run)")


def check_road(sc: Scenario) -> None:
    """The road can be built: netconvert runs on a curved road now (the net is cached; about 1 s the first time),
    so that an alignment netconvert cannot build as asked is an :class:`InputError` before any folder exists."""
    from stplan.alignments import is_straight

    if not is_straight(sc.road.road_alignment()):
        why = _road_problem(sc.road)
        if why:
            raise InputError(f"road: netconvert cannot build this alignment as asked: {why}")


@functools.lru_cache(maxsize=64)
def _road_problem(road) -> str:
    """Why netconvert's net of ``road`` is not the road the scenario asks for ("" if it is); once per road."""
    from .network import build_network

    try:
        build_network(road)
    except SimulationError as exc:
        text = str(exc)
        return text.split(".net.xml: ", 1)[-1]  # the cache's file name tells the user nothing
    return ""


def check_scenario(sc: Scenario, gui: bool = False) -> None:
    """Everything a run of ``sc`` needs besides its output folder: artefacts, SUMO and the road's net."""
    check_artefacts(sc)
    check_sumo(gui)
    check_road(sc)


def check_run(sc: Scenario, out_dir, *, gui: bool = False, overwrite: bool = False) -> None:
    """All checks before :func:`sumo_bridge.run_scenario` creates ``out_dir``: output, artefacts, SUMO, display.

    Raises
    ------
    InputError
        ``out_dir`` may not be written by a run (see :func:`stplan.outdir.check_out_dir`).
    EnvironmentFault
        ``out_dir`` cannot be written, SUMO is missing, ``gui`` without a display.
    ArtefactError
        The path cluster or the surrogate the run needs is missing or corrupted.
    """
    check_out_dir(out_dir, "run", overwrite=overwrite, inputs=run_inputs(sc))
    check_scenario(sc, gui=gui)
