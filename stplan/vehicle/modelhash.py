"""The hash of the roll-model family that trained artefacts depend on (:data:`MODEL_HASH`).

It covers the parameters, the default driver and the integration settings, so it needs
:mod:`~stplan.vehicle.params`, :mod:`~stplan.vehicle.driver` and
:mod:`~stplan.vehicle.simulate`. It lives in its own module above all three, because the
driver and the simulation import the parameters: kept in ``params.py`` it needed an import
cycle (imports inside the function and a module ``__getattr__``).

The stability surrogate records :data:`MODEL_HASH` with its training data and warns when it
is loaded against a different model (:mod:`stplan.stability.artefact`).
"""
from __future__ import annotations

import dataclasses
import hashlib

from stplan.vehicle import _kernels as K
from stplan.vehicle import driver as D
from stplan.vehicle import simulate as S
from stplan.vehicle.params import DEFAULT_BRAKES, MODEL_VERSION, Geometry, canonical_json, make_params, params_hash

__all__ = ["MODEL_HASH", "model_hash"]

# the payloads whose parameters enter the hash: the family from empty to fully loaded [kg]
_FAMILY_PAYLOADS_KG = (0.0, 10_000.0, 20_000.0, 30_000.0, 40_000.0)


def model_hash(geometry: Geometry | None = None) -> str:
    """Hash of the model family the LTR artefacts depend on.

    Covers the parameters at 0/10/20/30/40 t payload (default payload CG rule),
    :data:`~stplan.vehicle.params.MODEL_VERSION`, the default driver and its gain policy,
    the brakes, the integration step and the state layout.

    Parameters
    ----------
    geometry : Geometry, optional
        Primary data of the combination; the default one when None.

    Returns
    -------
    str
        sha256 (hex) of the canonical JSON of all of it.
    """
    hashes = [params_hash(make_params(m, geometry)) for m in _FAMILY_PAYLOADS_KG]
    doc = {
        "model_version": MODEL_VERSION,
        "family": hashes,
        "driver": dataclasses.asdict(D.DEFAULT_DRIVER),
        "brakes": dataclasses.asdict(DEFAULT_BRAKES),
        "gain_policy": [D.GAIN_DELTA, D.GAIN_MU, D.GAIN_SPEEDS.tolist()],
        "numerics": {"dt": S.DT, "states": K.NS, "start_gap": S.START_GAP_M, "settle": S.SETTLE_S},
        "tracking_limit_m": S.TRACKING_LIMIT_M,
    }
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()


#: hash of the default model family (:func:`model_hash` of the default geometry)
MODEL_HASH: str = model_hash()
