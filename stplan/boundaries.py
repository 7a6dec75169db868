"""The roll-stability boundaries by name: ``make_boundary("physics")`` and the default choice.

The registry sits above the implementations (:mod:`stplan.vehicle.boundary`,
:mod:`stplan.stability.boundary`, :mod:`stplan.boundary`); neither of them imports it, and
the planner uses it only to turn a name into a boundary. Each factory imports its
implementation when it is called, so naming the unconstrained boundary loads neither the
roll model's kernels nor the surrogate.

Boundaries:

* ``surrogate`` - the Transformer surrogate of LTR_max with a conformal upper bound
  (:mod:`stplan.stability`), the paper's method;
* ``physics`` - every candidate simulated closed loop by the embedded roll model
  (:mod:`stplan.vehicle.boundary`), exact but slower;
* ``unconstrained`` - no roll boundary at all (the ablation ``stplan-unconstrained``).
"""
from __future__ import annotations

from typing import Callable

from stplan.boundary import StabilityBoundary, UnconstrainedBoundary
from stplan.errors import InputError

__all__ = ["BOUNDARIES", "make_boundary", "default_boundary_name"]


def _surrogate(**kwargs) -> StabilityBoundary:
    from stplan.stability.boundary import SurrogateBoundary  # noqa: PLC0415 - loads the surrogate only when asked for

    return SurrogateBoundary(**kwargs)


def _physics(**kwargs) -> StabilityBoundary:
    from stplan.vehicle.boundary import PhysicsBoundary  # noqa: PLC0415 - loads the roll model only when asked for

    return PhysicsBoundary(**kwargs)


#: name -> factory of the boundary (keyword arguments passed through)
BOUNDARIES: dict[str, Callable[..., StabilityBoundary]] = {
    "surrogate": _surrogate,
    "physics": _physics,
    "unconstrained": UnconstrainedBoundary,
}


def make_boundary(name: str, **kwargs) -> StabilityBoundary:
    """Build a boundary by name (``surrogate``, ``physics`` or ``unconstrained``).

    Raises
    ------
    stplan.errors.InputError
        ``name`` is not a known boundary.
    """
    try:
        factory = BOUNDARIES[name]
    except KeyError:
        raise InputError(f"unknown boundary {name!r}; choose one of {', '.join(BOUNDARIES)}") from None
    return factory(**kwargs)


def default_boundary_name() -> str:
    """``surrogate`` when a trained surrogate ships with the package, else ``unconstrained``."""
    from stplan.stability.artefact import shipped_model_available  # noqa: PLC0415 - a file check, no torch

    return "surrogate" if shipped_model_available() else "unconstrained"
