"""Parameters of the 3-axle tractor + 2-axle semitrailer ("3-S2") and their payload dependence.

The numbers and their sources are tabulated in ``docs/roll_model.md#parameters`` (tags: [R] read
in a public repository, [E] engineering estimate, [L] literature, [C] computed):

* tractor geometry, masses, radii of gyration, I_xz, wheel radius: AU GAVLAB ``vehiclesim``
  ``5a_config.yaml`` (TahnT-Auburn/vehiclesim) [R]; track widths: comments of the same file [R];
* tractor sprung-CG height 1.12 m: GOPS fork (TroyZhangFawang/GOPS) ``pyth_semitruck6dofin.py`` [R];
* trailer tare sprung mass 6000 kg and tare inertias I_x 9 960 / I_z 180 000 kg m^2: GOPS fork
  (``ms_tl``, 9959.7, 179992) and vehiclesim [R]; kingpin-to-axle distances: vehiclesim (f1, f2) [R];
* fifth-wheel roll stiffness 3.55e6 N m/rad: GOPS ``Semitruck7DoF`` (``ka``) [R];
* roll stiffness/damping per axle, roll-centre heights, tyre vertical stiffness, cornering
  coefficients, fifth-wheel height, cargo-box dimensions, payload density: engineering estimates
  [E] bracketed by Volvo/Ghandriz et al. (ToheedGh/Multitrailer-Vehicle-Simulation
  ``parameters.m``), GOPS and vehiclesim values [R];
* load-sensitive tyre (cornering stiffness CC * Fz with -10 %/100 % load degression, friction
  degression 0.10 / steer 0.17): Ghandriz et al. (IEEE Access 2020) [R].

Payload (an input). :func:`make_params` takes the payload mass and, optionally, the height of
its centre of gravity above the ground (``payload_cg_m``). The payload is a homogeneous box on
the cargo floor, 7.303 m behind the kingpin, over the full floor area (15.9 x 2.46 m); its
fill height is ``2 (payload_cg_m - floor height)``, so a CG height between the floor (1.25 m)
and the middle of the box (2.60 m) can be asked for. Without ``payload_cg_m`` the CG follows
from the **default rule**: a bulk density of 300 kg/m^3 filled from the floor up, capped at
the roof (:data:`DEFAULT_PAYLOAD_DENSITY`). A 40-t payload would need 133 m^3 at that density,
more than the box's 105.6 m^3, so the default 40-t payload fills the box to the roof: a
uniform 379 kg/m^3 load with its CG at 2.60 m, the highest CG any homogeneous 40-t load can
have in this van (the conservative choice for a roll-safety planner). 20 t sits at 2.10 m, 10 t
at 1.68 m. For scale: the trucking rule of thumb for average freight is 10 lb/ft^3 (160
kg/m^3; 53-ft van, 3400 ft^3 for 34 000 lb: Paige Logistics, "Understanding cubic feet"),
so every payload above ~17 t in this van is denser than average freight and "weighs out".
SRT of this default (``stplan vehicle srt``): see ``docs/roll_model_fidelity.md``.

Suspension roll stiffness and axle load. The roll stiffness per axle ``roll_stiffness`` is
given at the axle loads of the 20-t payload (US legal gross, 36 t; :data:`ROLL_STIFFNESS_REF_PAYLOAD_KG`).
The drive and trailer axles are air-sprung: an air spring at levelled ride height carries its
load by its pressure, so its stiffness grows in proportion to the load and the bounce
frequency stays nearly constant over the load range (Gillespie, *Fundamentals of Vehicle
Dynamics*, SAE 1992, ch. 6 [L]; "almost constant system natural frequency throughout the
normal vehicle load range", diracdelta.co.uk *Air spring* [P]). The air-spring part of the
roll stiffness is ``m_s (2 pi f)^2 s^2 / 4`` (sprung mass on the axle m_s, bounce frequency
f = 1.5 Hz [E], spring spacing s = 1.0 m [R vehiclesim ``ts``]); the rest (axle torsion through
the trailing arms, the "auxiliary" roll stiffness) does not depend on load. Per trailer axle
this gives 0.88 / 1.00 / 1.12 MN m/rad at 0 / 20 / 40 t; the steer axle (leaf springs)
keeps 0.40 MN m/rad.

Axles and tyres (issue 12). Each axle rolls on its tyre vertical springs with its own roll
angle (unsprung roll inertia: radius of gyration 0.4 x track [E], the wheel ends at half the
track carry most of the mass); the suspension spring and damper act between body and axle.
Tyre relaxation length 0.8 m per axle [L]: truck tyres 0.6-1.0 m (Pacejka, *Tyre and Vehicle
Dynamics*, 3rd ed. 2012, ch. 7, sigma = C_Falpha / C_Fy, cornering over lateral carcass
stiffness; docs/roll_model.md#tyre).

Validated range. Above ~25 t payload the tandem loads exceed usual legal limits (9.5 t per
axle; 40 t gives 12.4 t per drive and 12.9 t per trailer axle):
:attr:`VehicleParams.outside_validated_range` says so. The paper's 40-t cases need those
loads. The model extrapolates the suspension with the air-spring law above and the tyres with
their load-sensitivity law (-10 % cornering stiffness and friction per 100 % overload per
tyre); real axles for such loads would have stiffer springs and larger tyres, so treat 40-t
figures as those of this overloaded 3-S2, not of a legal 40-t-payload combination (which would
have a tri-axle trailer).

:func:`params_hash` is a sha256 of the canonical JSON of the parameters plus
:data:`MODEL_VERSION`; :data:`stplan.vehicle.modelhash.MODEL_HASH` hashes the default family (several payloads) so any
change of physics (bump ``MODEL_VERSION``) or of a parameter changes it. The stability
surrogate records it and refuses a model it was not trained on.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from stplan.errors import InputError
from stplan.units import G

__all__ = [
    "MODEL_VERSION",
    "DEFAULT_PAYLOAD_DENSITY",
    "ROLL_STIFFNESS_REF_PAYLOAD_KG",
    "payload_cg_range",
    "PAYLOAD_MAX_KG",
    "AXLE_NAMES",
    "Geometry",
    "VehicleParams",
    "BrakeConfig",
    "DEFAULT_BRAKES",
    "brake_config",
    "make_params",
    "params_hash",
    "canonical_json",
]

# Bump on any change of the equations (dynamics, tyre, load model, driver law) so that
# MODEL_HASH, and with it every artefact trained on the model, changes.
# 3: axle roll on tyre springs, relative damping, contact-patch slip, relaxation, load-scaled air springs;
# 4: forward speed as a state, brakes (lag, ABS or lock), drive force, pitch load transfer, combined slip
MODEL_VERSION = "3s2-yawroll-4"
PAYLOAD_MAX_KG = 40_000.0  # largest payload the parameter family covers [kg]
AXLE_NAMES = ("steer", "drive1", "drive2", "trailer1", "trailer2")
DEFAULT_PAYLOAD_DENSITY = 300.0  # payload bulk density of the default CG rule [kg/m^3] [E]
ROLL_STIFFNESS_REF_PAYLOAD_KG = 20_000.0  # payload at which Geometry.roll_stiffness holds [kg]


@dataclass(frozen=True)
class Geometry:
    """Primary (measured or estimated) data of the combination, before payload is added."""

    # --- tractor (6x4), stations measured from the tractor sprung CG, + forward
    x_steer_s1: float = 1.384  # sprung CG -> steer axle [m] [R vehiclesim a]
    x_drive1_s1: float = -3.616  # sprung CG -> first drive axle [m] [R vehiclesim b1]
    x_drive2_s1: float = -4.886  # sprung CG -> second drive axle [m] [R vehiclesim b2]
    x_fifth_s1: float = -4.251  # sprung CG -> fifth wheel (= drive-tandem centre) [m] [R vehiclesim c]
    m_s1: float = 6493.0  # tractor sprung mass [kg] [R]
    m_u_steer: float = 570.0  # steer-axle unsprung mass [kg] [R]
    m_u_drive: float = 785.0  # unsprung mass per drive axle [kg] [R]
    i_xs1: float = 6875.0  # tractor sprung roll inertia about its CG (Rx 1.029 m) [kg m^2] [R]
    i_zs1: float = 19658.0  # tractor sprung yaw inertia about its CG (Rz 1.740 m) [kg m^2] [R]
    i_xz1: float = 130.0  # tractor sprung roll-yaw product of inertia [kg m^2] [R]
    h_cg_s1: float = 1.12  # tractor sprung CG height above ground [m] [R GOPS fork 1.123]
    h_fifth: float = 1.20  # fifth-wheel height above ground [m] [E]
    front_overhang: float = 1.40  # steer axle -> front bumper [m] [E] (conventional/cab-over ~1.3-1.5 m)
    tractor_width: float = 2.55  # body width [m] [E]
    # --- semitrailer (53-ft van, tandem), stations measured from the kingpin, + rearward
    x_axle4_k: float = 13.124  # kingpin -> first trailer axle [m] [R vehiclesim f1]
    x_axle5_k: float = 14.412  # kingpin -> second trailer axle [m] [R vehiclesim f2]
    x_tare_k: float = 7.303  # kingpin -> tare sprung CG [m] [R vehiclesim d]
    m_tare: float = 6000.0  # trailer tare sprung mass [kg] [R GOPS fork]
    m_u_trailer: float = 665.0  # unsprung mass per trailer axle [kg] [R]
    i_x_tare: float = 9960.0  # tare sprung roll inertia about its CG [kg m^2] [R]
    i_z_tare: float = 180000.0  # tare sprung yaw inertia about its CG [kg m^2] [R]
    h_cg_tare: float = 1.50  # tare sprung CG height [m] [E]
    cargo_length: float = 15.9  # cargo box length [m] [E]
    cargo_width: float = 2.46  # cargo box width [m] [E]
    cargo_height: float = 2.70  # cargo box height [m] [E]
    floor_height: float = 1.25  # cargo floor height above ground [m] [E]
    x_payload_k: float = 7.303  # kingpin -> payload centre [m] [E]
    payload_density: float = DEFAULT_PAYLOAD_DENSITY  # bulk density of the default payload box [kg/m^3] [E]
    trailer_front_k: float = 0.91  # trailer front wall ahead of the kingpin [m] [E] (36 in setback)
    trailer_length: float = 16.15  # trailer body length (53 ft) [m]
    trailer_width: float = 2.60  # trailer body width [m]
    # --- suspensions and tyres, per axle (steer, drive, drive, trailer, trailer)
    track: tuple = (2.03, 1.863, 1.863, 1.863, 1.863)  # track (dual-pair centres) [m] [R vehiclesim]
    tyres_per_side: tuple = (1, 2, 2, 2, 2)  # tyres per side [-]
    roll_stiffness: tuple = (0.40e6, 0.60e6, 0.60e6, 1.0e6, 1.0e6)  # suspension roll stiffness at the 20-t loads [N m/rad] [E]
    air_suspension: tuple = (False, True, True, True, True)  # air-sprung axles (roll stiffness grows with load) [E]
    air_bounce_hz: float = 1.5  # bounce frequency of an air-sprung axle's sprung load [Hz] [E]
    air_spring_spacing: float = 1.0  # lateral spacing of the air springs [m] [R vehiclesim ts]
    roll_damping: tuple = (20e3, 30e3, 30e3, 50e3, 50e3)  # suspension roll damping, body-to-axle rate [N m s/rad] [E]
    axle_roll_gyration: float = 0.4  # unsprung roll radius of gyration / track [-] [E]
    relaxation_length: tuple = (0.8, 0.8, 0.8, 0.8, 0.8)  # tyre lateral relaxation length [m] [L Pacejka 2012]
    roll_centre: tuple = (0.55, 0.75, 0.75, 0.75, 0.75)  # roll-centre height [m] [E]
    wheel_radius: float = 0.510  # effective wheel radius = unsprung CG height [m] [R vehiclesim]
    k_tyre: float = 0.85e6  # vertical stiffness per tyre [N/m] [E]
    cornering_coeff: tuple = (6.0, 10.0, 10.0, 10.0, 10.0)  # cornering stiffness / Fz at Fz_nom [1/rad] [E]
    mu_degression: tuple = (0.17, 0.10, 0.10, 0.10, 0.10)  # friction load sensitivity kappa_mu [-] [R Ghandriz]
    cornering_degression: float = 0.10  # cornering-stiffness load degression [-/(dFz/Fz_nom)] [R Ghandriz]
    degression_floor: float = 0.30  # lower bound of both degression factors [-] [E]
    fz_nominal: float = 25_000.0  # nominal tyre load of the load-sensitivity laws [N]
    # --- fifth wheel
    k_fifth: float = 3.55e6  # fifth-wheel roll coupling stiffness [N m/rad] [R GOPS ka]
    c_fifth: float = 5.0e4  # fifth-wheel roll coupling damping [N m s/rad] [E]
    steering_ratio: float = 25.0  # steering-wheel / road-wheel angle [-] [R GOPS TruckSim coupling]


@dataclass(frozen=True)
class VehicleParams:
    """Derived model parameters for one payload (symbols of docs/roll_model.md#axes-signs-symbols).

    Stations ``x_axle`` are measured from the unit's reference point O_j (x-station of the whole
    unit's CG, at roll-axis height), + forward. Axles: steer, drive 1, drive 2 (tractor, j=1),
    trailer 1, trailer 2 (semitrailer, j=2).
    """

    payload_kg: float  # payload in the trailer [kg]
    payload_cg_m: float  # payload CG height above ground [m] (the floor height for no payload)
    # tractor
    m1: float  # tractor total mass [kg]
    m_s1: float  # tractor sprung mass [kg]
    h_s1: float  # tractor sprung CG above its roll axis [m]
    dx_s1: float  # sprung CG ahead of O_1 [m]
    i_z1: float  # tractor yaw inertia about O_1 [kg m^2]
    i_xs1: float  # tractor sprung roll inertia about its CG [kg m^2]
    i_xz1: float  # tractor roll-yaw product [kg m^2]
    c: float  # O_1 -> fifth wheel (behind O_1) [m]
    h_c1: float  # fifth wheel above the tractor roll axis [m]
    x_rear: float  # O_1 -> drive-tandem centre (negative: behind) [m]
    x_front: float  # O_1 -> front bumper [m]
    # trailer
    m2: float  # trailer total mass [kg]
    m_s2: float  # trailer sprung mass incl. payload [kg]
    h_s2: float  # trailer sprung CG above its roll axis [m]
    h_cg2: float  # trailer sprung CG height above ground [m]
    dx_s2: float  # sprung CG ahead of O_2 [m]
    i_z2: float  # trailer yaw inertia about O_2 [kg m^2]
    i_xs2: float  # trailer sprung roll inertia about its CG [kg m^2]
    i_xz2: float  # trailer roll-yaw product [kg m^2]
    e: float  # kingpin -> O_2 (kingpin ahead of O_2) [m]
    l2: float  # kingpin -> trailer-tandem centre [m]
    trailer_front: float  # kingpin -> trailer front wall (ahead) [m]
    trailer_rear: float  # kingpin -> trailer rear end (behind) [m]
    w_k: float  # static kingpin load [N]
    h_unit1: float  # whole-tractor CG height above ground (sprung + unsprung) [m]
    h_unit2: float  # whole-trailer CG height above ground (sprung + unsprung) [m]
    h_fifth: float  # fifth-wheel (kingpin) height above ground [m]
    k5: float  # fifth-wheel roll stiffness [N m/rad]
    c5: float  # fifth-wheel roll damping [N m s/rad]
    # per axle (5-tuples)
    unit: tuple  # 0 tractor, 1 trailer [-]
    x_axle: tuple  # station from O_j, + forward [m]
    track: tuple  # [m]
    tyres_per_side: tuple  # [-]
    roll_stiffness: tuple  # [N m/rad]
    roll_damping: tuple  # body-to-axle [N m s/rad]
    roll_centre: tuple  # roll-centre height [m]
    m_u: tuple  # unsprung mass [kg]
    i_u: tuple  # unsprung roll inertia about its own CG [kg m^2]
    relaxation_length: tuple  # tyre lateral relaxation length [m]
    h_u: tuple  # unsprung CG height [m]
    k_t: tuple  # vertical tyre stiffness per side [N/m]
    cornering_coeff: tuple  # [1/rad]
    mu_degression: tuple  # [-]
    w_s: tuple  # static sprung load on the axle [N]
    fz0: tuple  # static axle load (sprung + unsprung) [N]
    # tyre law
    cornering_degression: float  # [-]
    degression_floor: float  # [-]
    fz_nominal: float  # [N]
    # misc
    gravity: float  # [m/s^2]
    steering_ratio: float  # steering-wheel / road-wheel [-]
    tractor_width: float  # [m]
    trailer_width: float  # [m]

    @property
    def gcw(self) -> float:
        """Gross combination weight [N] (= sum of the static axle loads)."""
        return float(sum(self.fz0))

    @property
    def outside_validated_range(self) -> bool:
        """True when a tandem carries more than 9.5 t per axle (payload above ~25 t).

        The parameters are extrapolated there (air-spring law, tyre load sensitivity): see
        the module docstring.
        """
        return max(self.fz0[1:]) / self.gravity > 9500.0

    def to_dict(self) -> dict:
        """Plain dict of the fields (tuples as lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


def _roll_axis_height(x: float, x_a: float, h_a: float, x_b: float, h_b: float) -> float:
    """Height of the roll axis through (x_a, h_a) and (x_b, h_b) at station x."""
    return h_a + (h_b - h_a) * (x - x_a) / (x_b - x_a)


def payload_cg_range(geometry: Geometry | None = None) -> tuple[float, float]:
    """Heights a homogeneous payload's CG can have: (floor, floor + half the box height) [m]."""
    geo = geometry or Geometry()
    return geo.floor_height, geo.floor_height + 0.5 * geo.cargo_height


def _payload_box(geo: Geometry, m_p: float, payload_cg_m: float | None) -> tuple[float, float, float]:
    """CG height, roll and yaw inertia about its own CG of the payload box ``(h_p, I_x, I_z)``."""
    if m_p <= 0.0:
        return geo.floor_height, 0.0, 0.0
    if payload_cg_m is None:
        fill = min(m_p / (geo.payload_density * geo.cargo_length * geo.cargo_width), geo.cargo_height)
    else:
        fill = 2.0 * (payload_cg_m - geo.floor_height)
    h_p = geo.floor_height + 0.5 * fill
    i_xp = m_p * (geo.cargo_width**2 + fill**2) / 12.0
    i_zp = m_p * (geo.cargo_length**2 + geo.cargo_width**2) / 12.0
    return h_p, i_xp, i_zp


def _static_loads(geo: Geometry, m_p: float) -> tuple[float, tuple, tuple]:
    """Kingpin load and per-axle static sprung loads / unsprung masses (load-equalising tandems, docs/roll_model.md#axle-roll-balance-and-wheel-lift)."""
    g = G
    m_s2 = geo.m_tare + m_p
    x_s2_k = (geo.m_tare * geo.x_tare_k + m_p * geo.x_payload_k) / m_s2
    l2 = 0.5 * (geo.x_axle4_k + geo.x_axle5_k)
    w_k = m_s2 * g * (l2 - x_s2_k) / l2
    w_trailer_axle = 0.5 * (m_s2 * g - w_k)
    a_s = geo.x_steer_s1  # steer axle -> sprung CG
    c_s = geo.x_steer_s1 - geo.x_fifth_s1  # steer axle -> fifth wheel
    l_t = geo.x_steer_s1 - 0.5 * (geo.x_drive1_s1 + geo.x_drive2_s1)  # steer -> drive-tandem centre
    w_1 = (geo.m_s1 * g * (l_t - a_s) + w_k * (l_t - c_s)) / l_t
    w_drive = 0.5 * (geo.m_s1 * g + w_k - w_1)
    w_s = (w_1, w_drive, w_drive, w_trailer_axle, w_trailer_axle)
    m_u = (geo.m_u_steer, geo.m_u_drive, geo.m_u_drive, geo.m_u_trailer, geo.m_u_trailer)
    return w_k, w_s, m_u


def _roll_stiffness(geo: Geometry, w_s: tuple) -> tuple:
    """Suspension roll stiffness per axle at sprung loads ``w_s`` [N m/rad] (air springs scale with load)."""
    _, w_ref, _ = _static_loads(geo, ROLL_STIFFNESS_REF_PAYLOAD_KG)
    per_kg = (2.0 * math.pi * geo.air_bounce_hz) ** 2 * geo.air_spring_spacing**2 / 4.0  # [N m/rad per kg]
    return tuple(k + (per_kg * (w - wr) / G if air else 0.0)
                 for k, air, w, wr in zip(geo.roll_stiffness, geo.air_suspension, w_s, w_ref))


def _tractor(geo: Geometry) -> dict:
    """Tractor reference point O_1 (whole-unit CG station), inertias and roll-axis geometry."""
    xs = (0.0, geo.x_steer_s1, geo.x_drive1_s1, geo.x_drive2_s1)
    ms = (geo.m_s1, geo.m_u_steer, geo.m_u_drive, geo.m_u_drive)
    m1 = sum(ms)
    x_o1 = sum(m * x for m, x in zip(ms, xs)) / m1  # O_1 relative to sprung CG
    dx_s1 = -x_o1
    x_ax1 = tuple(x - x_o1 for x in xs[1:])
    c = -(geo.x_fifth_s1 - x_o1)
    x_tandem1 = 0.5 * (x_ax1[1] + x_ax1[2])
    # tractor roll axis through the steer and drive-tandem-centre roll centres
    h_ra_s1 = _roll_axis_height(dx_s1, x_ax1[0], geo.roll_centre[0], x_tandem1, geo.roll_centre[1])
    h_ra_5 = _roll_axis_height(-c, x_ax1[0], geo.roll_centre[0], x_tandem1, geo.roll_centre[1])
    return dict(
        m1=m1, m_s1=geo.m_s1, h_s1=geo.h_cg_s1 - h_ra_s1, dx_s1=dx_s1,
        i_z1=geo.i_zs1 + geo.m_s1 * dx_s1**2 + sum(m * x**2 for m, x in zip(ms[1:], x_ax1)),
        i_xs1=geo.i_xs1, i_xz1=geo.i_xz1, c=c, h_c1=geo.h_fifth - h_ra_5, x_rear=x_tandem1,
        x_front=x_ax1[0] + geo.front_overhang, x_ax1=x_ax1,
    )


def _trailer(geo: Geometry, m_p: float, payload_cg_m: float | None) -> dict:
    """Semitrailer with payload: O_2 (whole-unit CG station), inertias, roll-axis geometry (docs/roll_model.md#payload)."""
    h_p, i_xp, i_zp = _payload_box(geo, m_p, payload_cg_m)
    m_s2 = geo.m_tare + m_p
    x_s2_k = (geo.m_tare * geo.x_tare_k + m_p * geo.x_payload_k) / m_s2  # kingpin -> sprung CG (behind)
    h_cg2 = (geo.m_tare * geo.h_cg_tare + m_p * h_p) / m_s2
    i_xs2 = geo.i_x_tare + geo.m_tare * (geo.h_cg_tare - h_cg2) ** 2 + i_xp + m_p * (h_p - h_cg2) ** 2
    m_u2 = geo.m_u_trailer
    m2 = m_s2 + 2.0 * m_u2
    e = (m_s2 * x_s2_k + m_u2 * (geo.x_axle4_k + geo.x_axle5_k)) / m2  # kingpin -> O_2 (behind)
    x_ax2 = (e - geo.x_axle4_k, e - geo.x_axle5_k)
    i_z2 = (geo.i_z_tare + geo.m_tare * (e - geo.x_tare_k) ** 2 + i_zp + m_p * (e - geo.x_payload_k) ** 2
            + sum(m_u2 * x**2 for x in x_ax2))
    l2 = 0.5 * (geo.x_axle4_k + geo.x_axle5_k)
    # trailer roll axis through the fifth wheel and the trailer-tandem roll centre
    h_ra_s2 = _roll_axis_height(x_s2_k, 0.0, geo.h_fifth, l2, geo.roll_centre[3])
    return dict(
        payload_cg_m=h_p, m2=m2, m_s2=m_s2, h_s2=h_cg2 - h_ra_s2, h_cg2=h_cg2, dx_s2=e - x_s2_k, i_z2=i_z2,
        i_xs2=i_xs2, i_xz2=0.0, e=e, l2=l2, trailer_front=geo.trailer_front_k,
        trailer_rear=geo.trailer_length - geo.trailer_front_k, x_ax2=x_ax2,
    )


@functools.lru_cache(maxsize=256)
def _make_params_cached(payload_kg: float, geo: Geometry, payload_cg_m: float | None) -> VehicleParams:
    g = G
    tr = _tractor(geo)
    tl = _trailer(geo, payload_kg, payload_cg_m)
    w_k, w_s, m_u = _static_loads(geo, payload_kg)
    x_axle = tr.pop("x_ax1") + tl.pop("x_ax2")
    m_ud = 2.0 * geo.m_u_drive
    h_unit1 = (geo.m_s1 * geo.h_cg_s1 + (geo.m_u_steer + m_ud) * geo.wheel_radius) / (geo.m_s1 + geo.m_u_steer + m_ud)
    h_unit2 = (tl["m_s2"] * tl["h_cg2"] + 2.0 * geo.m_u_trailer * geo.wheel_radius) / tl["m2"]
    return VehicleParams(
        payload_kg=float(payload_kg), **tr, **tl, w_k=w_k, k5=geo.k_fifth, c5=geo.c_fifth,
        h_unit1=h_unit1, h_unit2=h_unit2, h_fifth=geo.h_fifth,
        unit=(0, 0, 0, 1, 1),
        x_axle=x_axle,
        track=tuple(geo.track),
        tyres_per_side=tuple(geo.tyres_per_side),
        roll_stiffness=_roll_stiffness(geo, w_s),
        roll_damping=tuple(geo.roll_damping),
        roll_centre=tuple(geo.roll_centre),
        m_u=m_u,
        i_u=tuple(m * (geo.axle_roll_gyration * t) ** 2 for m, t in zip(m_u, geo.track)),
        relaxation_length=tuple(geo.relaxation_length),
        h_u=(geo.wheel_radius,) * 5,
        k_t=tuple(n * geo.k_tyre for n in geo.tyres_per_side),
        cornering_coeff=tuple(geo.cornering_coeff),
        mu_degression=tuple(geo.mu_degression),
        w_s=w_s,
        fz0=tuple(w + m * g for w, m in zip(w_s, m_u)),
        cornering_degression=geo.cornering_degression,
        degression_floor=geo.degression_floor,
        fz_nominal=geo.fz_nominal,
        gravity=g,
        steering_ratio=geo.steering_ratio,
        tractor_width=geo.tractor_width,
        trailer_width=geo.trailer_width,
    )


def make_params(payload_kg: float = 0.0, geometry: Geometry | None = None, payload_cg_m: float | None = None) -> VehicleParams:
    """Model parameters for a trailer payload (docs/roll_model.md#payload).

    Parameters
    ----------
    payload_kg : float
        Payload in the semitrailer [kg], 0 to 40 000.
    geometry : Geometry, optional
        Primary data; the default is the documented 3-S2 combination.
    payload_cg_m : float, optional
        Height of the payload's CG above the ground [m], within :func:`payload_cg_range`
        (1.25-2.60 m: a homogeneous box over the cargo floor). None (default): the default
        rule, density :data:`DEFAULT_PAYLOAD_DENSITY` filled from the floor, capped at the
        roof (2.60 m at 40 t, 2.10 m at 20 t). Ignored without payload.

    Returns
    -------
    VehicleParams

    Raises
    ------
    InputError
        If the payload is outside [0, 40 000] kg, the CG outside the box, or either is not finite.
    """
    p = float(payload_kg)
    if not math.isfinite(p) or p < 0.0 or p > PAYLOAD_MAX_KG + 1e-9:
        raise InputError(f"payload must be within 0-{PAYLOAD_MAX_KG / 1000:.0f} t, got {p / 1000:g} t")
    geo = geometry or Geometry()
    cg = None
    if payload_cg_m is not None and p > 0.0:
        cg = float(payload_cg_m)
        lo, hi = payload_cg_range(geo)
        if not (math.isfinite(cg) and lo < cg <= hi + 1e-9):
            raise InputError(f"payload_cg_m (payload CG height) must be within ({lo:g}, {hi:g}] m "
                             f"(a homogeneous load on the cargo floor), got {cg:g} m")
        cg = min(cg, hi)
    return _make_params_cached(p, geo, cg)


@dataclass(frozen=True)
class BrakeConfig:
    """Brakes, drive and the longitudinal speed controller (docs/roll_model.md#longitudinal-dynamics-and-braking).

    The brake demand is one number, a requested deceleration [m/s^2]; the pressure fraction is
    ``demand / full_decel`` and every axle gets the same fraction of its full-pressure force,
    which is in proportion to its static load (``full_decel / g`` x static axle load: the
    balance of a load-sensing EBS, equal adhesion utilisation at static loads). The pressure
    follows the command with a first-order lag ``lag_s``.
    """

    lag_s: float = 0.40  # air-brake pressure build-up (and release) time constant [s] [L FMVSS 121 S5.3.3: 60 psi in <= 0.45 s]
    full_decel: float = 9.81  # deceleration asked for at full pressure, unlimited friction [m/s^2] [E] (locks any axle on mu <= 1)
    abs: tuple = (True, True, True, True, True)  # ABS per axle (steer, drive1, drive2, trailer1, trailer2); False: can lock [-]
    abs_efficiency: float = 0.90  # longitudinal force under ABS (and traction control) / friction mu_t Fz [-] [L 0.85-0.95]
    drive_power_w: float = 300e3  # largest drive power at the wheels [W] [E] (a 350-kW engine, ~85 % to the wheels)
    engine_brake_power_w: float = 150e3  # engine-brake power at the wheels [W] [E]
    engine_brake_max_decel: float = 1.0  # largest engine-brake force / total mass [m/s^2] [E]
    drive_lag_s: float = 0.05  # drive/engine-brake force lag [s] [E] (fast: the tyre drag of a lane change is held within mm/s)
    pitch_lag_s: float = 0.15  # lag of the pitch load transfer behind the forces [s] [E] (pitch mode ~1.5-2 Hz, damped)
    speed_gain: float = 1.0  # speed controller: wanted acceleration per m/s of speed error [1/s] [E]
    service_decel: float = 3.0  # largest deceleration the speed controller asks of the service brakes [m/s^2]
    slide_ratio: float = 0.85  # friction of a locked, sliding tyre / its peak friction [-] [L 0.7-0.9 on dry asphalt]
    fade_speed: float = 0.5  # below this speed the brake force fades linearly to zero at standstill [m/s] [E]

    def __post_init__(self):
        if len(self.abs) != 5:
            raise InputError(f"BrakeConfig.abs needs one flag per axle (5), got {len(self.abs)}")
        for name in ("lag_s", "full_decel", "abs_efficiency", "drive_lag_s", "pitch_lag_s", "speed_gain", "fade_speed"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise InputError(f"BrakeConfig.{name} must be > 0, got {v}")
        for name in ("abs_efficiency", "slide_ratio"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise InputError(f"BrakeConfig.{name} must be within (0, 1], got {v}")


DEFAULT_BRAKES = BrakeConfig()
LOCK_AXLES = {"none": (), "trailer": (3, 4), "drive": (1, 2), "steer": (0,), "all": (0, 1, 2, 3, 4)}


def brake_config(lock: str = "none", base: BrakeConfig = DEFAULT_BRAKES) -> BrakeConfig:
    """``base`` with ABS removed from a group of axles: ``lock`` = "none", "trailer", "drive", "steer" or "all".

    Without ABS an axle's wheels lock when the brake demand exceeds its friction (they then
    slide: the trailer axles locked swing the trailer out, the drive axles locked jackknife the
    tractor).
    """
    if lock not in LOCK_AXLES:
        raise InputError(f"lock must be one of {', '.join(LOCK_AXLES)}, got {lock!r}")
    flags = tuple(i not in LOCK_AXLES[lock] for i in range(5))
    return dataclasses.replace(base, abs=flags)


def canonical_json(obj) -> str:
    """``obj`` as JSON that is the same text in every process: floats by ``repr``, keys sorted, no spaces."""

    def norm(v):
        if isinstance(v, float):
            return float(repr(v)) if math.isfinite(v) else str(v)
        if isinstance(v, (list, tuple)):
            return [norm(x) for x in v]
        if isinstance(v, dict):
            return {k: norm(x) for k, x in v.items()}
        if isinstance(v, (np.floating,)):
            return float(v)
        if isinstance(v, (np.integer,)):
            return int(v)
        return v

    return json.dumps(norm(obj), sort_keys=True, separators=(",", ":"))


def params_hash(params: VehicleParams) -> str:
    """sha256 (hex) of the canonical JSON of ``params`` and :data:`MODEL_VERSION`.

    Stable across processes and platforms (floats are written with ``repr``, keys sorted).
    """
    payload = canonical_json({"model_version": MODEL_VERSION, "params": params.to_dict()})
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()
