"""Parameters: payload dependence against the payload table of docs/roll_model.md#parameters, hashes."""
import subprocess
import sys

import numpy as np
import pytest

from stplan.errors import InputError
from stplan.units import G
from stplan.vehicle.modelhash import MODEL_HASH, model_hash
from stplan.vehicle.params import Geometry, make_params, params_hash, payload_cg_range

# docs/roll_model.md#parameters, payload table: payload -> (h_cg2, h_s2, I_xs2, I_z2, W_k [t], axle loads [t], GCW [t])
TABLE = {
    0.0: (1.50, 0.54, 9960, 226054, 2.82, (5.47, 2.99, 2.26), 16.0),
    20_000.0: (1.96, 1.00, 26562, 664871, 12.21, (5.47, 7.69, 7.56), 36.0),
    40_000.0: (2.46, 1.50, 60745, 1097450, 21.60, (5.47, 12.38, 12.86), 56.0),
}


@pytest.mark.parametrize("payload", sorted(TABLE))
def test_payload_enters_as_the_notes_table(payload):
    p = make_params(payload)
    h_cg2, h_s2, i_xs2, i_z2, w_k, loads, gcw = TABLE[payload]
    assert p.h_cg2 == pytest.approx(h_cg2, abs=0.006)
    assert p.h_s2 == pytest.approx(h_s2, abs=0.006)
    assert p.i_xs2 == pytest.approx(i_xs2, rel=1e-3)
    assert p.i_z2 == pytest.approx(i_z2, rel=1e-3)
    assert p.w_k / G / 1000 == pytest.approx(w_k, abs=0.006)
    t = np.array(p.fz0) / G / 1000
    assert t[[0, 1, 3]] == pytest.approx(loads, abs=0.006)
    # static loads carry exactly the whole combination
    assert p.gcw / G == pytest.approx(p.m1 + p.m2, rel=1e-12)
    assert p.gcw / G / 1000 == pytest.approx(gcw, abs=0.05)


def test_tractor_geometry_matches_the_notes():
    p = make_params(0.0)
    assert p.dx_s1 == pytest.approx(0.682, abs=1e-3)
    assert p.i_z1 == pytest.approx(45_740, rel=1e-3)
    assert p.x_axle[:3] == pytest.approx((2.066, -2.934, -4.204), abs=1e-3)
    assert p.c == pytest.approx(3.569, abs=1e-3)
    assert p.h_c1 == pytest.approx(0.45, abs=1e-9)
    # the fifth wheel sits on the drive-tandem centre (the lane-change reference point)
    assert p.x_rear == pytest.approx(-p.c, abs=1e-12)


def test_heavier_payload_raises_the_trailer_cg_and_flags_the_range():
    hs = [make_params(m).h_cg2 for m in (0, 10e3, 20e3, 30e3, 40e3)]
    assert np.all(np.diff(hs) > 0)
    assert not make_params(20e3).outside_validated_range
    assert make_params(40e3).outside_validated_range


@pytest.mark.parametrize("bad", [-1.0, 40_001.0, float("nan")])
def test_payload_out_of_range_is_an_input_error(bad):
    with pytest.raises(InputError):
        make_params(bad)


def test_hash_is_stable_across_processes_and_sensitive():
    code = "from stplan.vehicle.params import make_params, params_hash; from stplan.vehicle import MODEL_HASH; print(params_hash(make_params(12345.0)), MODEL_HASH)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == [params_hash(make_params(12345.0)), MODEL_HASH]
    assert params_hash(make_params(12345.0)) != params_hash(make_params(12346.0))
    assert model_hash(Geometry(k_fifth=3.0e6)) != MODEL_HASH
    assert len(MODEL_HASH) == 64


def test_payload_cg_is_an_input_and_the_default_rule_is_documented():
    lo, hi = payload_cg_range()
    assert (lo, hi) == pytest.approx((1.25, 2.60))
    # default rule: 300 kg/m^3 from the floor, capped at the roof
    assert make_params(40_000.0).payload_cg_m == pytest.approx(2.60)
    assert make_params(20_000.0).payload_cg_m == pytest.approx(1.25 + 0.5 * 20_000.0 / (300.0 * 15.9 * 2.46))
    p = make_params(40_000.0, payload_cg_m=2.1)
    assert p.payload_cg_m == pytest.approx(2.1)
    assert p.h_cg2 < make_params(40_000.0).h_cg2 and p.i_xs2 < make_params(40_000.0).i_xs2
    # the same CG as the default rule gives the same parameters
    assert make_params(40_000.0, payload_cg_m=2.6) == make_params(40_000.0)
    # loads do not depend on the CG height; without payload the CG is ignored
    assert p.fz0 == make_params(40_000.0).fz0
    assert make_params(0.0, payload_cg_m=2.0) == make_params(0.0)
    assert params_hash(p) != params_hash(make_params(40_000.0))


@pytest.mark.parametrize("cg", [1.25, 2.7, float("nan")])
def test_payload_cg_outside_the_box_is_an_input_error(cg):
    with pytest.raises(InputError, match="payload_cg_m"):
        make_params(20_000.0, payload_cg_m=cg)


def test_air_sprung_roll_stiffness_grows_with_the_axle_load():
    """Drive and trailer axles are air-sprung (stiffness ~ load); the steer axle's leaf springs are not."""
    k0, k20, k40 = (np.array(make_params(m).roll_stiffness) for m in (0.0, 20_000.0, 40_000.0))
    assert k20 == pytest.approx(Geometry().roll_stiffness)  # the given values hold at the 20-t loads
    assert k0[0] == k20[0] == k40[0]
    assert np.all(k0[1:] < k20[1:]) and np.all(k20[1:] < k40[1:])
    # the air-spring part: m_s (2 pi f)^2 s^2 / 4 per kg of sprung load
    geo = Geometry()
    per_kg = (2 * np.pi * geo.air_bounce_hz) ** 2 * geo.air_spring_spacing**2 / 4
    dw = (np.array(make_params(40_000.0).w_s) - np.array(make_params(20_000.0).w_s)) / G
    assert k40[3] - k20[3] == pytest.approx(per_kg * dw[3])
    assert k40[3] == pytest.approx(1.118e6, rel=2e-3)


def test_axle_inertia_and_relaxation_are_in_the_parameters():
    p = make_params(20_000.0)
    assert p.i_u == pytest.approx(tuple(m * (0.4 * t) ** 2 for m, t in zip(p.m_u, p.track)))
    assert all(0.6 <= s <= 1.0 for s in p.relaxation_length)  # truck tyres (Pacejka 2012)
