"""The one implementation of the yaw-roll equations: numba-compiled RHS, RK4 step, run loops.

Why hand-written: no maintained Python library models an articulated tractor-semitrailer in
yaw *and* roll with per-axle load transfer and wheel lift (vehicle-dynamics packages cover
single-track cars, linear models or need a commercial solver); ``docs/roll_model.md`` defines the model and ``docs/roll_model_fidelity.md`` the axle, damper, slip and
relaxation physics of model version 3 (issue 12), which this module implements. Why numba:
the same right-hand side serves the batched dataset/boundary runs (a loop over runs,
``prange``) and the single vehicle in the SUMO loop, where numpy's per-call overhead would
dominate. One code path, no numpy twin to keep in agreement. ``cache=True`` writes the
compiled code to ``__pycache__`` beside this file, so only the first import on a fresh
checkout pays the compile time.

Layout (all float64):

* state ``y`` (``NS`` = 32): X1, Y1 (O_1 in the world), psi1, gamma = psi1 - psi2, v1, r1, r2,
  phi1, dphi1, phi2, dphi2, delta (road-wheel angle, the steering actuator state), then per
  axle (steer, drive 1, drive 2, trailer 1, trailer 2) the axle roll angles phi_u (``S_PHIU``),
  their rates (``S_DPHIU``) and the relaxed tyre slips zeta = tan(alpha') (``S_ZETA``); the
  first ``NS_LAT`` = 27 are those of model version 3; then (version 4) the forward speed u,
  the drive force, the brake level and the two pitch load changes (``S_U`` ...);
* scalar parameters ``ps`` (indices ``P_*``) and per-axle parameters ``pa[5, NA]`` (``A_*``),
  packed from :class:`stplan.vehicle.params.VehicleParams` by :func:`stplan.vehicle.dynamics.pack`;
* auxiliary outputs ``aux`` (``X_*``): unit lateral accelerations, loads, LTRs, tyre forces,
  driver command, path errors;
* the road a run follows: a table ``road[NR, samples]`` uniform in station (``R_*``: position,
  tangent, curvature) with its header in the driver vector (``D_RS0`` ...), and the path as
  offset(station) samples. The driver works in the local road frame at the rear axle
  (docs/roll_model.md#driver-on-curved-roads); on a straight road (``D_RFLAT``) that frame is
  the road's own and the arithmetic is that of the former fixed-frame driver, to the bit.

The physics (model version 3):

* every axle rolls (``phi_u``, absolute) on its tyre vertical springs about its roll centre,
  which is a point of the unit's roll axis; its left/right load difference is the tyre-spring
  force ``dF = k_t T phi_u / 2``, saturated at half the axle load (a lifted wheel carries
  nothing; the axle then turns freely on its loaded side, so rollover emerges);
* the suspension spring and damper act between body and axle:
  ``M_i = K_i (phi_j - phi_u,i) + C_i (dphi_j - dphi_u,i)``;
* axle roll equation, about the roll centre (d'Alembert, small angles):
  ``(I_u + m_u e^2) ddphi_u + m_u e a_rc = h_r F_y + M_i + G_i phi_u - T dF``, with
  ``e = h_r - h_u`` (roll centre above the unsprung CG), ``a_rc`` the lateral acceleration of
  the roll centre and ``G_i = W_s h_r + m_u g h_u`` (the loads riding on the rolled axle);
* the contact patch lies ``h_r`` below the roll centre, so its lateral velocity is that of
  the roll axis plus ``h_r dphi_u``: the slip uses it;
* first-order tyre relaxation on the slip (Pacejka's single-contact-point model):
  ``dzeta/dt = (u_axle / sigma) (z - zeta)``, z the kinematic tan(slip), force F(zeta, Fz);
* Newton-Euler per unit with the fifth-wheel force as an unknown (docs/roll_model.md#equations-of-motion); the unsprung
  masses add ``m_u e ddphi_u`` to the lateral and yaw equations of their unit.

Longitudinal dynamics (model version 4, docs/roll_model.md#longitudinal-dynamics-and-braking): the
tractor's forward speed is a state; its longitudinal equation joins the units' system with
du as an unknown (the fifth-wheel constraint stays exact: du enters the trailer's equations
through the hitch kinematics). Brake forces per axle from one brake level (first-order
air-brake lag), a drive force at the drive axles (lagged), combined slip by a friction
ellipse, ABS (force limited to eta mu_t Fz) or wheel lock (sliding), and quasi-static pitch
load transfer (lagged states) from the longitudinal and hitch forces.

RHS algorithm: the loads (from phi_u and the pitch states) and the tyre forces (from zeta, the
brake level and the drive force) are functions of the state, so one pass is exact: tyres,
then the linear system in the 13 unknowns ``[dv1, dr1, dr2, ddphi1, ddphi2, Fhx, Fhy, du,
ddphi_u(5)]``. Each axle row holds only its own ``ddphi_u``, so the axles are eliminated
first (a Schur complement onto the 8x8 system of the units, LU-factorised once per RHS call)
and back-substituted. One more solve with a unit drive force gives d(du)/dF_d: the speed
controller's exact feed-forward.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# ----------------------------------------------------------------------------- state
S_X, S_Y, S_PSI, S_GAM, S_V1, S_R1, S_R2, S_PHI1, S_DPHI1, S_PHI2, S_DPHI2, S_DEL = range(12)
NAX = 5
S_PHIU = 12  # 12..16 axle roll angles [rad]
S_DPHIU = 17  # 17..21 axle roll rates [rad/s]
S_ZETA = 22  # 22..26 relaxed tyre slips tan(alpha') [-]
NS_LAT = 27  # the lateral/roll states end here (what the linearisation and the LQ driver see)
# longitudinal states (model version 4, docs/roll_model.md#longitudinal-dynamics-and-braking)
S_U = 27  # tractor forward speed [m/s]
S_FD = 28  # drive (+) / engine-brake (-) force at the drive axles, after the driveline lag [N]
S_BRK = 29  # brake level: fraction of full brake pressure after the air-brake lag [-]
S_DNF = 30  # steer-axle load change from pitch (quasi-static, lagged) [N]
S_DNK = 31  # kingpin load change from pitch [N]
NS = 32
U_MIN = 1.0  # speed below which the slips are computed with U_MIN (no low-speed tyre model) [m/s]

# ----------------------------------------------------------------------------- scalar params
(P_M1, P_MS1, P_HS1, P_IZ1, P_IXS1, P_J1, P_C, P_HC1, P_WK, P_M2, P_MS2, P_HS2, P_IZ2, P_IXS2,
 P_J2, P_E, P_K5, P_C5, P_G, P_XR, P_L2, P_FZN, P_CDEG, P_FLOOR, P_DXS1, P_DXS2,
 P_H1, P_H2, P_H5, P_MT, P_TAUB, P_AFULL, P_ETA, P_PDRV, P_PRET, P_ARET, P_TAUD, P_TAUP, P_KV, P_ASERV,
 P_VFADE, P_SLIDE) = range(42)
NP = 42
# P_H1 / P_H2: whole-unit CG heights above ground, P_H5 fifth-wheel height [m]; P_MT total mass [kg];
# brakes and drive (stplan.vehicle.params.BrakeConfig): P_TAUB air-brake lag [s], P_AFULL deceleration
# demanded at full pressure [m/s^2], P_ETA ABS efficiency [-], P_PDRV drive power at the wheels [W],
# P_PRET engine-brake power [W], P_ARET its largest deceleration [m/s^2], P_TAUD driveline lag [s],
# P_TAUP pitch (load-transfer) lag [s], P_KV speed-controller gain [1/s], P_ASERV its largest service
# deceleration [m/s^2], P_VFADE speed below which the brake force fades to zero at standstill [m/s],
# P_SLIDE friction of a locked (sliding) tyre / its peak [-]
# ----------------------------------------------------------------------------- axle params
# A_IU: roll inertia of the axle about its roll centre (I_u + m_u e^2); A_E: e = h_r - h_u;
# A_SIG: tyre relaxation length
# A_LOCK: 1 if the axle has no ABS (its wheels lock when the demand exceeds the friction);
# A_BFULL: its brake force at full pressure [N]; A_LT: its share of its group's pitch load change
(A_X, A_UNIT, A_T, A_N, A_K, A_C, A_HR, A_MU, A_HU, A_KT, A_CC, A_KMU, A_WS, A_FZ0, A_IU, A_E, A_SIG,
 A_LOCK, A_BFULL, A_LT) = range(20)
NA = 20
# ----------------------------------------------------------------------------- driver params
(D_TP, D_TAU, D_MAXD, D_MAXR, D_GV0, D_GDV, D_XP, D_LAW, D_DTC, D_NW, D_NG, D_HOLD, D_TCTRL,
 D_RS0, D_RDS, D_RN, D_RFLAT, D_SR, D_FFT, D_LMODE, D_VT, D_BCMD, D_BDEC, D_BT0, D_AFF) = range(25)
ND = 25
# longitudinal inputs: D_LMODE 0 = speed control towards D_VT [m/s] (drive force, engine brake,
# service brakes), 1 = brake demand D_BCMD [m/s^2] (drive released), 2 = speed prescribed (an
# external force at the tractor CG holds it: the reference of model version 3); D_BDEC / D_BT0: a batch run's
# brake demand [m/s^2] and the time it starts [s] (the steppers switch to mode 1 then); D_AFF the
# target speed's rate of change, fed forward by the speed controller [m/s^2]
# D_LAW: 0 single-point preview (continuous), 1 LQ preview (command held over each step);
# D_NG: length of the steady-gain table at the start of ``gtab``; the LQ gains follow it:
# NKX state gains (order LQ_STATES), D_NW preview gains, then the NFF curvature feed-forward
# gains c1 [rad m], c2 [rad m^2]: delta_ff = kappa (c1 + c2 |kappa|). D_HOLD is scratch space: the LQ command of the current step, written by the
# steppers (each run has its own row); D_TCTRL the period of the LQ controller (the command is
# updated every round(D_TCTRL / dt) steps, at least every step).
# The road the path is laid along (its x = station s, its y = offset d): D_RS0, D_RDS, D_RN
# station of the first sample, spacing and number of samples of the road table; D_RFLAT 1 for
# a straight road (zero curvature: the local frame is the road's own and one projection step
# is exact); D_SR scratch space: the rear axle's station at the last evaluation, the start of
# the next projection; D_FFT how far ahead of the rear axle the feed-forward reads the road
# curvature [s of travel].
LQ_STATES = (S_PSI, S_GAM, S_V1, S_R1, S_R2, S_PHI1, S_DPHI1, S_PHI2, S_DPHI2, S_DEL,
             12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26)
NKX = 25
NFF = 2
# ----------------------------------------------------------------------------- road table
# rows of a road table (NR, samples), uniform in station: position [m], tangent cos/sin [-],
# signed curvature [1/m] (from stplan.road.RoadReference)
R_X, R_Y, R_C, R_S, R_K = range(5)
NR = 5
# ----------------------------------------------------------------------------- aux outputs
X_AY1 = 0  # tractor lateral acceleration at its sprung-mass CG (vehicle axes, gravity not included) [m/s^2]
X_AY2 = 1  # trailer lateral acceleration at its sprung-mass CG [m/s^2]
X_LTR1 = 2  # tractor LTR
X_LTR2 = 3  # trailer LTR
X_LTRT = 4  # whole-vehicle LTR
X_LTRNS = 5  # LTR without the steer axle
X_LTRA = 6  # 6..10 per-axle LTR
X_FZL = 11  # 11..15 left-side load [N]
X_FZR = 16  # 16..20 right-side load [N]
X_FY = 21  # 21..25 axle lateral force in unit axes [N]
X_UTIL = 26  # largest tyre friction utilisation |F|/(mu_t Fz) over all sides [-]
X_FHX = 27  # hitch force on the tractor, tractor x [N]
X_FHY = 28  # hitch force on the tractor, tractor y [N]
X_DCMD = 29  # driver road-wheel command [rad]
X_EP = 30  # preview error [m]
X_XT = 31  # cross-track error of the tractor rear-axle centre (+ = path to the left) [m]
X_XL = 32  # road station of the rear-axle centre [m]
X_U2 = 33  # trailer forward speed [m/s]
X_DEL = 34  # road-wheel angle applied [rad]
X_AYO1 = 35  # tractor lateral acceleration at O_1 (whole-unit CG station, roll-axis height) [m/s^2]
X_AYO2 = 36  # trailer lateral acceleration at O_2 [m/s^2]
X_OFF = 37  # lateral offset of the rear-axle centre from the road reference line (+ = left) [m]
X_AX = 38  # tractor longitudinal acceleration du - v1 r1 (+ forward) [m/s^2]
X_FX = 39  # 39..43 axle longitudinal force in unit axes [N]
X_UA = 44  # 44..48 largest friction utilisation of the axle's two sides [-]
X_PCMD = 49  # brake pressure command (fraction of full) [-]
X_FDC = 50  # drive-force command [N]
NX = 51

WK_N = 8  # unknowns of the unit system: [dv1, dr1, dr2, ddphi1, ddphi2, Fhx, Fhy, du]
# scratch rows: 0-7 the 8x8 matrix, then slip, Fy, dFz, b, z, axle moments, roll-centre
# accelerations, Fx, brake yaw moments, dynamic axle loads, unit right-hand side, its solution, axle utilisation
WK_ROWS = 21
ST_OK, ST_DIVERGED, ST_ROLLOVER, ST_JACKKNIFE, ST_OFFPATH = 0, 1, 2, 3, 4
# terminal-event limits (docs/roll_model.md#ltr-and-flags)
LIFT_LTR = 0.99  # |LTR| at which a wheel (side) counts as lifted
ROLL_PHI2_MAX = 0.25  # trailer roll angle treated as rollover [rad]
JACKKNIFE_GAMMA = 0.5235987755982988  # 30 deg [rad]
OFFPATH_MAX = 3.0  # cross-track error treated as loss of control [m]

# summary columns of a run
(M_LTR1, M_LTR2, M_LTRT, M_LTRREAR, M_LTRNS, M_XT, M_AY1, M_AY2, M_GAM, M_DEL, M_UTIL,
 M_LIFT, M_TLIFT, M_SAT, M_TEND, M_STEPS, M_DEC) = range(17)
NM = 17  # M_DEC: largest deceleration -a_x [m/s^2]
SAT_UTIL = 0.95  # utilisation above which a tyre side counts as saturated [-]


@njit(cache=True, inline="always")
def _combined(z, fzt, fxd, lock, eta, slide, cc, mu, kmu, cdeg, floor, inv_fzn):
    """Brush/Fiala tyre with a friction ellipse: ``(F_x, F_y, utilisation)`` per tyre.

    ``z`` = tan(slip), ``fzt`` the load, ``fxd`` the longitudinal force asked for (drive +,
    brake -). The peak is mu_t Fz (load-sensitive mu_t). A wheel that can lock (``lock``: no
    ABS) and is asked for more braking than mu_t Fz slides: the sliding friction ``slide`` mu_t Fz
    acts against the sliding velocity (direction (-1, z) / sqrt(1 + z^2) in wheel axes). Else
    the longitudinal force is the demand, limited to ``eta`` mu_t Fz with ABS/traction control
    (mu_t Fz without: a wheel about to lock), and the lateral force is Fiala's with the same
    cornering stiffness and the peak that the ellipse leaves, sqrt((mu_t Fz)^2 - F_x^2)
    (docs/roll_model.md#combined-slip-friction-ellipse). With ``fxd`` = 0 this is the pure-slip Fiala law of model
    version 3: F = C_alpha z (1 - q |z| + q^2 z^2 / 3) for q |z| < 1, else mu_t Fz sign(z),
    q = C_alpha / (3 mu_t Fz).
    """
    if fzt <= 0.0:
        return 0.0, 0.0, 0.0
    dfz = fzt * inv_fzn - 1.0
    fc = 1.0 - cdeg * dfz
    if fc < floor:
        fc = floor
    fm = 1.0 - kmu * dfz
    if fm < floor:
        fm = floor
    ca = cc * fzt * fc
    fmax = mu * fm * fzt
    if fmax <= 0.0:
        return 0.0, 0.0, 1.0
    if lock and -fxd >= fmax:
        s = 1.0 / math.sqrt(1.0 + z * z)
        return -slide * fmax * s, slide * fmax * z * s, 1.0
    cap = fmax if lock else eta * fmax
    fx = fxd
    if fx > cap:
        fx = cap
    elif fx < -cap:
        fx = -cap
    fym = fmax if fx == 0.0 else math.sqrt(fmax * fmax - fx * fx)
    if fym <= 0.0:
        return fx, 0.0, 1.0
    q = ca / (3.0 * fym)
    qz = q * abs(z)
    if qz < 1.0:
        shape = 1.0 - qz + qz * qz / 3.0
        fy = ca * z * shape
    else:
        fy = fym if z > 0.0 else -fym
    if fx == 0.0:
        return 0.0, fy, abs(fy) / fmax
    return fx, fy, math.sqrt(fx * fx + fy * fy) / fmax


@njit(cache=True, inline="always")
def _fiala(z, fzt, cc, mu, kmu, cdeg, floor, inv_fzn):
    """Pure lateral slip (no longitudinal force): ``(F_y, utilisation)`` of :func:`_combined` (stplan.vehicle.tyre)."""
    _fx, fy, ut = _combined(z, fzt, 0.0, False, 1.0, 1.0, cc, mu, kmu, cdeg, floor, inv_fzn)
    return fy, ut


@njit(cache=True, inline="always")
def _lu(a, piv):
    """In-place LU with partial pivoting of the 8x8 unit matrix (sign-symmetric: mirrored inputs give mirrored outputs)."""
    n = WK_N
    for k in range(n):
        p = k
        amax = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > amax:
                amax = abs(a[i, k])
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
        d = a[k, k]
        for i in range(k + 1, n):
            a[i, k] = a[i, k] / d
            f = a[i, k]
            for j in range(k + 1, n):
                a[i, j] -= f * a[k, j]


@njit(cache=True, inline="always")
def _lu_solve(a, piv, b, z):
    n = WK_N
    for i in range(n):
        z[i] = b[i]
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = z[k]
            z[k] = z[p]
            z[p] = tmp
    for i in range(1, n):
        s = z[i]
        for j in range(i):
            s -= a[i, j] * z[j]
        z[i] = s
    for i in range(n - 1, -1, -1):
        s = z[i]
        for j in range(i + 1, n):
            s -= a[i, j] * z[j]
        z[i] = s / a[i, i]


@njit(cache=True, inline="always")
def _unit_matrix(am, ps, cg, sg):
    """The 8x8 Newton-Euler matrix of the units (docs/roll_model.md#equations-of-motion) in z = [dv1, dr1, dr2, ddphi1, ddphi2, Fhx, Fhy, du]."""
    c = ps[P_C]
    e = ps[P_E]
    hc1 = ps[P_HC1]
    m2 = ps[P_M2]
    ms1h = ps[P_MS1] * ps[P_HS1]
    ms2h = ps[P_MS2] * ps[P_HS2]
    for i in range(WK_N):
        for j in range(WK_N):
            am[i, j] = 0.0
    # E1-E3 tractor lateral, yaw, roll (dw = dv1 - c dr1 - hc1 ddphi1 is the fifth wheel's)
    am[0, 0] = ps[P_M1]
    am[0, 3] = -ms1h
    am[0, 6] = -1.0
    am[1, 1] = ps[P_IZ1]
    am[1, 3] = -ps[P_J1]
    am[1, 6] = c
    am[2, 0] = -ms1h
    am[2, 1] = -ps[P_J1]
    am[2, 3] = ps[P_IXS1] + ms1h * ps[P_HS1]
    am[2, 6] = hc1
    # E4 trailer longitudinal: m2 (cg du + a_u2 - sg dw - v2 r2) = Fx4 + Fx5 - (cg Fhx - sg Fhy)
    am[3, 0] = -m2 * sg
    am[3, 1] = m2 * sg * c
    am[3, 3] = m2 * sg * hc1
    am[3, 5] = cg
    am[3, 6] = -sg
    am[3, 7] = m2 * cg
    # E5 trailer lateral: m2 (sg du + a_v2 + cg dw - e dr2 + u2 r2) - ms2h ddphi2 = Fy4 + Fy5 - (sg Fhx + cg Fhy)
    am[4, 0] = m2 * cg
    am[4, 1] = -m2 * cg * c
    am[4, 2] = -m2 * e
    am[4, 3] = -m2 * cg * hc1
    am[4, 4] = -ms2h
    am[4, 5] = sg
    am[4, 6] = cg
    am[4, 7] = m2 * sg
    # E6 trailer yaw: Iz2 dr2 - J2 ddphi2 = x4 Fy4 + x5 Fy5 + Mz_brake - e (sg Fhx + cg Fhy)
    am[5, 2] = ps[P_IZ2]
    am[5, 4] = -ps[P_J2]
    am[5, 5] = e * sg
    am[5, 6] = e * cg
    # E7 trailer roll: (Ixs2 + ms2 hs2^2) ddphi2 - ms2h (sg du + cg dw - e dr2 + a_v2 + u2 r2) - J2 dr2 = ...
    am[6, 0] = -ms2h * cg
    am[6, 1] = ms2h * cg * c
    am[6, 2] = ms2h * e - ps[P_J2]
    am[6, 3] = ms2h * cg * hc1
    am[6, 4] = ps[P_IXS2] + ms2h * ps[P_HS2]
    am[6, 7] = -ms2h * sg
    # E0 tractor longitudinal: m1 (du - v1 r1) = Fx1 + Fx2 + Fx3 + Fhx
    am[7, 7] = ps[P_M1]
    am[7, 5] = -1.0


@njit(cache=True, inline="always")
def _roll_centre_acc(i, ps, pa, cg, sg, j):
    """Coefficient of z_j in the lateral acceleration of axle i's roll centre (the rest is a0)."""
    x = pa[i, A_X]
    if i < 3:
        if j == 0:
            return 1.0
        if j == 1:
            return x
        return 0.0
    if j == 0:
        return cg
    if j == 1:
        return -cg * ps[P_C]
    if j == 2:
        return x - ps[P_E]
    if j == 3:
        return -cg * ps[P_HC1]
    if j == 7:
        return sg
    return 0.0


@njit(cache=True, inline="always")
def _eliminate_axles(am, bb, ps, pa, cg, sg, rax, a0):
    """Schur complement of the axle rows onto the unit rows (lateral row, yaw row of each axle's unit).

    Axle row i: ``Iu_i ddphi_u,i + s_i (a_i . z + a0_i) = rax_i`` with ``s_i = m_u,i e_i``; the
    unit rows hold ``+ s_i ddphi_u,i`` (lateral) and ``+ s_i x_i ddphi_u,i`` (yaw).
    """
    for i in range(NAX):
        s = pa[i, A_MU] * pa[i, A_E]
        if s == 0.0:
            continue
        inv = 1.0 / pa[i, A_IU]
        r_lat = 0 if i < 3 else 4
        r_yaw = 1 if i < 3 else 5
        x = pa[i, A_X]
        for j in range(WK_N):
            aij = _roll_centre_acc(i, ps, pa, cg, sg, j)
            if aij != 0.0:
                am[r_lat, j] -= s * s * aij * inv
                am[r_yaw, j] -= s * x * s * aij * inv
        q = s * (rax[i] - s * a0[i]) * inv
        bb[r_lat] -= q
        bb[r_yaw] -= q * x


@njit(cache=True, inline="always")
def _slips(y, delta, pa, u, v2, u2, zt):
    """Kinematic tan(slip) at each contact patch (roll-axis velocity + h_r dphi_u; > 0 -> force to the left)."""
    v1 = y[S_V1]
    r1 = y[S_R1]
    r2 = y[S_R2]
    s0 = (v1 + pa[0, A_X] * r1 + pa[0, A_HR] * y[S_DPHIU]) / u
    td = math.tan(delta)
    zt[0] = (td - s0) / (1.0 + s0 * td)  # tan(delta - atan(s0))
    for i in range(1, NAX):
        vp = pa[i, A_HR] * y[S_DPHIU + i]
        if i < 3:
            zt[i] = -(v1 + pa[i, A_X] * r1 + vp) / u
        else:
            zt[i] = -(v2 + pa[i, A_X] * r2 + vp) / u2


@njit(cache=True, inline="always")
def _axle_loads(y, ps, pa, fzd):
    """Axle loads with the pitch load transfer (states S_DNF, S_DNK; docs/roll_model.md#longitudinal-load-transfer)."""
    dnf = y[S_DNF]
    dnk = y[S_DNK]
    for i in range(NAX):
        if i == 0:
            d = dnf
        elif i < 3:
            d = pa[i, A_LT] * (dnk - dnf)
        else:
            d = -pa[i, A_LT] * dnk
        f = pa[i, A_FZ0] + d
        fzd[i] = f if f > 0.0 else 0.0


@njit(cache=True, inline="always")
def _tyres(y, ps, pa, mu, cd, sd, fzd, fade, fy, fx, mz, dfz, ua):
    """Left/right loads from the axle roll (tyre springs, lift saturation) and combined-slip forces at the relaxed slips.

    Brake force per axle: brake level x its full-pressure force (equal on both sides), faded
    out below P_VFADE; the drive force is shared equally by the drive axles and sides (open
    differentials). Fills the unit-axes forces ``fy``, ``fx``, the brake/drive yaw moments
    ``mz`` (T/2 (F_x,right - F_x,left)) and the per-axle utilisation ``ua``; returns the largest.
    """
    fzn = 1.0 / ps[P_FZN]
    eta = ps[P_ETA]
    util = 0.0
    for i in range(NAX):
        half = 0.5 * fzd[i]
        d = 0.5 * pa[i, A_KT] * pa[i, A_T] * y[S_PHIU + i]
        if d >= half:
            d = half
        elif d <= -half:
            d = -half
        dfz[i] = d
        n = pa[i, A_N]
        z = y[S_ZETA + i]
        fxd = -0.5 * y[S_BRK] * pa[i, A_BFULL] * fade / n
        if i == 1 or i == 2:
            fxd += 0.25 * y[S_FD] / n
        lock = pa[i, A_LOCK] == 1.0
        fxr, fyr, ur = _combined(z, (half + d) / n, fxd, lock, eta, ps[P_SLIDE], pa[i, A_CC], mu, pa[i, A_KMU], ps[P_CDEG],
                                 ps[P_FLOOR], fzn)
        fxl, fyl, ul = _combined(z, (half - d) / n, fxd, lock, eta, ps[P_SLIDE], pa[i, A_CC], mu, pa[i, A_KMU], ps[P_CDEG],
                                 ps[P_FLOOR], fzn)
        fxs = n * (fxl + fxr)
        fys = n * (fyl + fyr)
        mz[i] = 0.5 * pa[i, A_T] * n * (fxr - fxl)
        if i == 0:  # wheel axes -> tractor axes
            fx[i] = fxs * cd - fys * sd
            fy[i] = fys * cd + fxs * sd
        else:
            fx[i] = fxs
            fy[i] = fys
        ua[i] = max(ur, ul)
        util = max(util, ur, ul)
    return util


@njit(cache=True, inline="always")
def _axle_moments(y, ps, pa, fy, dfz, fzd, rax):
    """Axle roll moments without inertia (h_r F_y + M_i + G_i phi_u - T dF); returns the units' suspension moments."""
    g = ps[P_G]
    ms_1 = 0.0
    ms_2 = 0.0
    for i in range(NAX):
        if i < 3:
            phi = y[S_PHI1]
            dphi = y[S_DPHI1]
        else:
            phi = y[S_PHI2]
            dphi = y[S_DPHI2]
        pu = y[S_PHIU + i]
        m = pa[i, A_K] * (phi - pu) + pa[i, A_C] * (dphi - y[S_DPHIU + i])
        gg = (pa[i, A_WS] + fzd[i] - pa[i, A_FZ0]) * pa[i, A_HR] + pa[i, A_MU] * g * pa[i, A_HU]
        rax[i] = pa[i, A_HR] * fy[i] + m + gg * pu - pa[i, A_T] * dfz[i]
        if i < 3:
            ms_1 += m
        else:
            ms_2 += m
    return ms_1, ms_2


@njit(cache=True, inline="always")
def _outputs(y, ps, pa, zz, ay1, ay2, dfz, fzd, fy, util, u2, aux):
    """Accelerations, loads, LTRs and forces into ``aux``."""
    aux[X_AYO1] = ay1
    aux[X_AYO2] = ay2
    # the sprung-mass CG (where the load and the accelerometers are, and what RA standards use)
    # lies dx_s ahead of O_j and h_s above the roll axis: it also feels the yaw and roll
    # accelerations (dx_s = (J_j - I_xzj) / (m_s h_s))
    aux[X_AY1] = ay1 + ps[P_DXS1] * zz[1] - ps[P_HS1] * zz[3]
    aux[X_AY2] = ay2 + ps[P_DXS2] * zz[2] - ps[P_HS2] * zz[4]
    s1 = 0.0
    n1 = 0.0
    s2 = 0.0
    n2 = 0.0
    for i in range(NAX):
        fz = fzd[i]
        aux[X_LTRA + i] = 2.0 * dfz[i] / fz if fz > 0.0 else 0.0
        aux[X_FZL + i] = 0.5 * fz - dfz[i]
        aux[X_FZR + i] = 0.5 * fz + dfz[i]
        aux[X_FY + i] = fy[i]
        if i < 3:
            s1 += 2.0 * dfz[i]
            n1 += fz
        else:
            s2 += 2.0 * dfz[i]
            n2 += fz
    aux[X_LTR1] = s1 / n1
    aux[X_LTR2] = s2 / n2
    aux[X_LTRT] = (s1 + s2) / (n1 + n2)
    aux[X_LTRNS] = (s1 - 2.0 * dfz[0] + s2) / (n1 - fzd[0] + n2)
    aux[X_UTIL] = util
    aux[X_FHX] = zz[5]
    aux[X_FHY] = zz[6]
    aux[X_U2] = u2
    aux[X_AX] = zz[7] - y[S_V1] * y[S_R1]


@njit(cache=True, inline="always")
def _longitudinal_commands(y, ps, drv, du, dudf, fade):
    """Drive-force and brake-pressure commands ``(F_cmd [N], p_cmd [-])`` (docs/roll_model.md#inputs-a-target-speed-or-a-brake-demand).

    Brake-demand mode: drive released, pressure = demand / P_AFULL. Speed mode: the wanted
    acceleration ``a = K_v (v_target - u)`` (not below -P_ASERV) and the exact drive force for
    it, ``F = F_d + (a - du) / (d du / d F_d)`` (the unit system is linear in F_d); what the
    drive axles cannot give (engine brake at most min(P_PRET / u, P_ARET m)) goes to the
    service brakes, whose force at pressure p is p P_AFULL m.
    """
    if drv[D_LMODE] == 1.0:
        p = drv[D_BCMD] / ps[P_AFULL]
        return 0.0, (p if p < 1.0 else 1.0)
    if drv[D_LMODE] == 2.0:
        return 0.0, 0.0
    u = y[S_U]
    mt = ps[P_MT]
    ueff = u if u > U_MIN else U_MIN
    a = ps[P_KV] * (drv[D_VT] - u) + drv[D_AFF]
    if a < -ps[P_ASERV]:
        a = -ps[P_ASERV]
    ftot = y[S_FD] + (a - du) / dudf - y[S_BRK] * ps[P_AFULL] * mt * fade
    fret = min(ps[P_PRET] / ueff, ps[P_ARET] * mt)
    if ftot >= -fret:
        f = ftot
        p = 0.0
    else:
        f = -fret
        p = (-ftot - fret) / (ps[P_AFULL] * mt)
    fmax = ps[P_PDRV] / ueff
    if f > fmax:
        f = fmax
    pmax = ps[P_ASERV] / ps[P_AFULL]
    if p > pmax:
        p = pmax
    return f, p


@njit(cache=True, inline="always")
def _pitch_targets(y, ps, pa, cg, sg, fx, zz):
    """Quasi-static pitch load changes ``(dN_steer, dN_kingpin)`` from the longitudinal forces (docs/roll_model.md#longitudinal-load-transfer).

    Trailer, moments about the ground under its tandem centre: ``dN_k l2 = -H (h2 - h5) - Fx_t h2``
    (H the hitch force on the trailer along it, Fx_t its tyres'). Tractor, about the ground under
    its drive-tandem centre: ``dN_f L = -(Fx_1 + Fhx) h1 + Fhx h5 + dN_k (x_k - x_d)``.
    """
    h5 = ps[P_H5]
    hh = -(cg * zz[5] - sg * zz[6])
    dnk = (-hh * (ps[P_H2] - h5) - (fx[3] + fx[4]) * ps[P_H2]) / ps[P_L2]
    xr = ps[P_XR]
    fx1 = fx[0] + fx[1] + fx[2]
    dnf = (-(fx1 + zz[5]) * ps[P_H1] + zz[5] * h5 + y[S_DNK] * (-ps[P_C] - xr)) / (pa[0, A_X] - xr)
    return dnf, dnk


@njit(cache=True, inline="always")
def _relaxation(y, delta, pa, u, v2, u2, zt, dy):
    """Kinematic slips into ``zt``; slip-relaxation and axle-roll-angle derivatives.

    No low-speed tyre model: below U_MIN the slips and the relaxation use U_MIN.
    """
    ue = u if u > U_MIN else U_MIN
    ue2 = u2 if u2 > U_MIN else U_MIN
    _slips(y, delta, pa, ue, v2, ue2, zt)
    for i in range(NAX):
        ua_i = ue if i < 3 else ue2
        dy[S_ZETA + i] = ua_i / pa[i, A_SIG] * (zt[i] - y[S_ZETA + i])
        dy[S_PHIU + i] = y[S_DPHIU + i]


@njit(cache=True, inline="always")
def _outputs_longitudinal(fx, ua, pcmd, fcmd, aux):
    for i in range(NAX):
        aux[X_FX + i] = fx[i]
        aux[X_UA + i] = ua[i]
    aux[X_PCMD] = pcmd
    aux[X_FDC] = fcmd


@njit(cache=True, inline="always")
def _kinematics(y, u, gdot, dy):
    """Pose and roll-angle derivatives."""
    cp = math.cos(y[S_PSI])
    sp = math.sin(y[S_PSI])
    dy[S_X] = u * cp - y[S_V1] * sp
    dy[S_Y] = u * sp + y[S_V1] * cp
    dy[S_PSI] = y[S_R1]
    dy[S_GAM] = gdot
    dy[S_PHI1] = y[S_DPHI1]
    dy[S_PHI2] = y[S_DPHI2]


@njit(cache=True, inline="always")
def _longitudinal_rates(y, ps, pa, drv, cg, sg, fx, zz, z7, fade, dy):
    """Drive-force, brake-level and pitch-state derivatives (first-order lags); returns the commands."""
    fcmd, pcmd = _longitudinal_commands(y, ps, drv, zz[7], z7[7], fade)
    dy[S_FD] = (fcmd - y[S_FD]) / ps[P_TAUD]
    dy[S_BRK] = (pcmd - y[S_BRK]) / ps[P_TAUB]
    dnf, dnk = _pitch_targets(y, ps, pa, cg, sg, fx, zz)
    dy[S_DNF] = (dnf - y[S_DNF]) / ps[P_TAUP]
    dy[S_DNK] = (dnk - y[S_DNK]) / ps[P_TAUP]
    return fcmd, pcmd


@njit(cache=True)
def mech_rhs(y, delta, ps, pa, mu, drv, dy, aux, wk, piv):
    """Mechanical and kinematic derivatives (all states but delta) for road-wheel angle ``delta``; fills ``aux``.

    The forward speed is the state ``y[S_U]``; ``drv`` carries the longitudinal inputs (D_LMODE,
    D_VT, D_BCMD), ``mu`` is the road friction. ``wk`` (float, shape (WK_ROWS, WK_N)) and ``piv``
    (int, WK_N) are scratch space, preallocated by the caller so that the RHS allocates nothing.
    """
    r1 = y[S_R1]
    r2 = y[S_R2]
    c = ps[P_C]
    hc1 = ps[P_HC1]
    m1 = ps[P_M1]
    m2 = ps[P_M2]
    ms1h = ps[P_MS1] * ps[P_HS1]
    ms2h = ps[P_MS2] * ps[P_HS2]
    g = ps[P_G]
    u = y[S_U]
    cg = math.cos(y[S_GAM])
    sg = math.sin(y[S_GAM])
    gdot = r1 - r2
    w = y[S_V1] - c * r1 - hc1 * y[S_DPHI1]  # fifth-wheel lateral velocity, tractor axes
    u2 = u * cg - w * sg  # trailer O_2 velocity, trailer axes
    v2 = u * sg + w * cg - ps[P_E] * r2
    a_u2 = -(u * sg + w * cg) * gdot  # velocity-dependent parts of du2/dt, dv2/dt
    a_v2 = (u * cg - w * sg) * gdot
    _kinematics(y, u, gdot, dy)
    zt, fy, dfz, bb, zz, rax, a0 = wk[8], wk[9], wk[10], wk[11], wk[12], wk[13], wk[14]
    fx, mz, fzd, e7, z7, ua = wk[15], wk[16], wk[17], wk[18], wk[19], wk[20]
    # ---- tyres: relaxation of the slips, loads, forces at the relaxed slips
    _relaxation(y, delta, pa, u, v2, u2, zt, dy)
    fade = u / ps[P_VFADE]  # the brakes oppose the motion; at standstill they hold (no force at u = 0)
    if fade > 1.0:
        fade = 1.0
    elif fade < -1.0:
        fade = -1.0
    _axle_loads(y, ps, pa, fzd)
    util = _tyres(y, ps, pa, mu, math.cos(delta), math.sin(delta), fzd, fade, fy, fx, mz, dfz, ua)
    ms_1, ms_2 = _axle_moments(y, ps, pa, fy, dfz, fzd, rax)
    m5 = ps[P_K5] * (y[S_PHI1] - y[S_PHI2]) + ps[P_C5] * (y[S_DPHI1] - y[S_DPHI2])
    # ---- the linear system: units, with the axles eliminated
    bb[0] = fy[0] + fy[1] + fy[2] - m1 * u * r1
    bb[1] = pa[0, A_X] * fy[0] + pa[1, A_X] * fy[1] + pa[2, A_X] * fy[2] + mz[0] + mz[1] + mz[2]
    bb[2] = ms1h * u * r1 + (ms1h * g + (ps[P_WK] + y[S_DNK]) * hc1) * y[S_PHI1] - ms_1 - m5
    bb[3] = fx[3] + fx[4] - m2 * (a_u2 - v2 * r2)
    bb[4] = fy[3] + fy[4] - m2 * (a_v2 + u2 * r2)
    bb[5] = pa[3, A_X] * fy[3] + pa[4, A_X] * fy[4] + mz[3] + mz[4]
    bb[6] = ms2h * (a_v2 + u2 * r2) + ms2h * g * y[S_PHI2] - ms_2 + m5
    bb[7] = fx[0] + fx[1] + fx[2] + m1 * y[S_V1] * r1
    for i in range(NAX):  # constant part of the roll-centre accelerations
        a0[i] = u * r1 if i < 3 else a_v2 + u2 * r2
    am = wk[0:WK_N]
    _unit_matrix(am, ps, cg, sg)
    _eliminate_axles(am, bb, ps, pa, cg, sg, rax, a0)
    _lu(am, piv)
    _lu_solve(am, piv, bb, zz)
    # the response to a unit drive force (the system is linear in it): for the speed controller,
    # and for the prescribed-speed reference (D_LMODE 2), where an external force at the tractor's
    # CG holds du = 0 as in model version 3
    for j in range(WK_N):
        e7[j] = 0.0
    e7[7] = 1.0
    _lu_solve(am, piv, e7, z7)
    if drv[D_LMODE] == 2.0:
        fext = -zz[7] / z7[7]
        for j in range(WK_N):
            zz[j] += fext * z7[j]
        zz[7] = 0.0
    # ---- back-substitution of the axle roll accelerations
    for i in range(NAX):
        acc = a0[i]
        for j in range(WK_N):
            acc += _roll_centre_acc(i, ps, pa, cg, sg, j) * zz[j]
        dy[S_DPHIU + i] = (rax[i] - pa[i, A_MU] * pa[i, A_E] * acc) / pa[i, A_IU]
    dy[S_V1] = zz[0]
    dy[S_R1] = zz[1]
    dy[S_R2] = zz[2]
    dy[S_DPHI1] = zz[3]
    dy[S_DPHI2] = zz[4]
    dy[S_U] = zz[7]
    fcmd, pcmd = _longitudinal_rates(y, ps, pa, drv, cg, sg, fx, zz, z7, fade, dy)
    ay1 = zz[0] + u * r1
    ay2 = a_v2 + cg * (zz[0] - c * zz[1] - hc1 * zz[3]) - ps[P_E] * zz[2] + u2 * r2 + sg * zz[7]
    _outputs(y, ps, pa, zz, ay1, ay2, dfz, fzd, fy, util, u2, aux)
    _outputs_longitudinal(fx, ua, pcmd, fcmd, aux)


# ----------------------------------------------------------------------------- road, path and driver
@njit(cache=True, inline="always")
def _path_eval(xl, x0, dx, py, pslope, n):
    """(offset, slope) of the path at station xl: cubic Hermite inside, straight lines outside."""
    s = (xl - x0) / dx
    if s <= 0.0:
        return py[0] + pslope[0] * (xl - x0), pslope[0]
    last = n - 1
    if s >= last:
        return py[last] + pslope[last] * (xl - (x0 + last * dx)), pslope[last]
    k = int(s)
    if k >= last:
        k = last - 1
    t = s - k
    y0 = py[k]
    y1 = py[k + 1]
    m0 = pslope[k] * dx
    m1 = pslope[k + 1] * dx
    t2 = t * t
    t3 = t2 * t
    yy = (2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * y1 + (t3 - t2) * m1
    sl = pslope[k] + t * (pslope[k + 1] - pslope[k])
    return yy, sl


@njit(cache=True)
def _road_at(s, road, rs0, rds, rn):
    """(x, y, cos theta, sin theta, kappa) of the road at station ``s``.

    Position: cubic Hermite between the samples with the sampled headings as tangents (a 0.5-m
    table of a 600-m arc is exact to ~1e-10 m); tangent: linear, renormalised; curvature:
    linear. Beyond the ends the road continues straight along its end tangent.
    """
    q = (s - rs0) / rds
    last = rn - 1
    if q < 0.0 or q > last:
        j = 0 if q < 0.0 else last
        h = s - (rs0 + j * rds)
        c = road[R_C, j]
        sn = road[R_S, j]
        return road[R_X, j] + h * c, road[R_Y, j] + h * sn, c, sn, 0.0
    k = int(q)
    if k >= last:
        k = last - 1
    t = q - k
    t2 = t * t
    t3 = t2 * t
    h00 = 2 * t3 - 3 * t2 + 1
    h10 = (t3 - 2 * t2 + t) * rds
    h01 = -2 * t3 + 3 * t2
    h11 = (t3 - t2) * rds
    c0 = road[R_C, k]
    c1 = road[R_C, k + 1]
    s0 = road[R_S, k]
    s1 = road[R_S, k + 1]
    x = h00 * road[R_X, k] + h10 * c0 + h01 * road[R_X, k + 1] + h11 * c1
    y = h00 * road[R_Y, k] + h10 * s0 + h01 * road[R_Y, k + 1] + h11 * s1
    kap = road[R_K, k] + t * (road[R_K, k + 1] - road[R_K, k])
    c = c0 + t * (c1 - c0)
    sn = s0 + t * (s1 - s0)
    # back to unit length (the chord of two unit vectors is up to (kappa ds)^2 / 8 short: 1e-6 m
    # at a 3.75-m offset on R = 300 m); one Newton step of 1/sqrt, exact to ~1e-13
    f = 1.5 - 0.5 * (c * c + sn * sn)
    return x, y, c * f, sn * f, kap


@njit(cache=True, inline="always")
def _line_at(s, road, rs0):
    """(x, y, cos theta, sin theta, 0) of a straight road at station ``s``: its first sample's tangent line."""
    h = s - rs0
    c = road[R_C, 0]
    sn = road[R_S, 0]
    return road[R_X, 0] + h * c, road[R_Y, 0] + h * sn, c, sn, 0.0


@njit(cache=True)
def road_point(s, flat, road, rs0, rds, rn):
    """(x, y, cos theta, sin theta, kappa) of the road at station ``s``, for Python callers."""
    if flat:
        return _line_at(s, road, rs0)
    return _road_at(s, road, rs0, rds, rn)


@njit(cache=True, inline="always")
def _road_frame(qx, qy, s, flat, road, rs0, rds, rn):
    """Local road frame near the foot of world point q: ``(s1, a, b, cx, cy, c, sn, kappa)``.

    ``s1`` is one Newton step from station ``s`` towards the foot of q (on a straight road
    any station serves: the frame stays at ``s``); ``C = (cx, cy)`` the road point at ``s1``,
    ``(c, sn)`` its tangent; q = C + a t + b n (n the left normal). The foot of q is at
    station ``s1 + a / (1 - kappa b)``, exact on a straight road.
    """
    if flat:
        cx, cy, c, sn, kap = _line_at(s, road, rs0)
        ex = qx - cx
        ey = qy - cy
        return s, c * ex + sn * ey, -sn * ex + c * ey, cx, cy, c, sn, kap
    cx, cy, c, sn, kap = _road_at(s, road, rs0, rds, rn)
    ex = qx - cx
    ey = qy - cy
    s = s + (c * ex + sn * ey) / (1.0 - kap * (-sn * ex + c * ey))
    cx, cy, c, sn, kap = _road_at(s, road, rs0, rds, rn)
    ex = qx - cx
    ey = qy - cy
    return s, c * ex + sn * ey, -sn * ex + c * ey, cx, cy, c, sn, kap


@njit(cache=True)
def project(qx, qy, s, road, rs0, rds, rn, iters):
    """Station and offset ``(s, d)`` of world point q on the road: ``iters`` Newton steps from station ``s``."""
    d = 0.0
    for _ in range(iters):
        s1, a, d, _cx, _cy, _c, _sn, kap = _road_frame(qx, qy, s, False, road, rs0, rds, rn)
        s = s1 + a / (1.0 - kap * d)
    return s, d


@njit(cache=True, inline="always")
def _path_error(s, b, kap, x0, dx, pyv, psl, n):
    """Normal distance (+ = path to the left) from the point at offset ``b`` on the road normal at station ``s`` to the path."""
    dp, sl = _path_eval(s, x0, dx, pyv, psl, n)
    f1 = 1.0 - kap * dp  # the path's tangent in the road frame is (f1, sl)
    return (dp - b) * f1 / math.sqrt(f1 * f1 + sl * sl)


@njit(cache=True, inline="always")
def _rear_frame(y, ps, drv, road):
    """Local road frame at the tractor rear-axle centre (see ``_road_frame``); updates the station hint D_SR."""
    psi = y[S_PSI]
    xr = ps[P_XR]
    rx = y[S_X] + xr * math.cos(psi)
    ry = y[S_Y] + xr * math.sin(psi)
    fr = _road_frame(rx, ry, drv[D_SR], drv[D_RFLAT] == 1.0, road, drv[D_RS0], drv[D_RDS], int(drv[D_RN]))
    drv[D_SR] = fr[0] + fr[1] / (1.0 - fr[7] * fr[2])
    return fr


@njit(cache=True)
def _single_point_error(y, ps, u, drv, road, fr, x0, dx, pyv, psl, n):
    """Normal distance of the predicted point (D_XP ahead of the rear axle, moved Tp along its velocity) to the path."""
    psi = y[S_PSI]
    cp = math.cos(psi)
    sp = math.sin(psi)
    xq = ps[P_XR] + drv[D_XP]
    vq = y[S_V1] + xq * y[S_R1]
    tp = drv[D_TP]
    px = y[S_X] + xq * cp + tp * (u * cp - vq * sp)
    py_ = y[S_Y] + xq * sp + tp * (u * sp + vq * cp)
    # station guess: the rear-axle frame's station plus the point's abscissa in that frame
    s = fr[0] + fr[5] * (px - fr[3]) + fr[6] * (py_ - fr[4])
    fq = _road_frame(px, py_, s, drv[D_RFLAT] == 1.0, road, drv[D_RS0], drv[D_RDS], int(drv[D_RN]))
    return _path_error(fq[0] + fq[1] / (1.0 - fq[7] * fq[2]), fq[2], fq[7], x0, dx, pyv, psl, n)


@njit(cache=True)
def _single_point_command(u, drv, gtab, ep):
    """delta_cmd = 2 e_p / (G(u) Tp^2), G the steady-state gain a_y/delta at this speed (from the table)."""
    ng = int(drv[D_NG])
    s = (u - drv[D_GV0]) / drv[D_GDV]
    if s <= 0.0:
        gain = gtab[0]
    elif s >= ng - 1:
        gain = gtab[ng - 1]
    else:
        k = int(s)
        gain = gtab[k] + (s - k) * (gtab[k + 1] - gtab[k])
    tp = drv[D_TP]
    dcmd = 2.0 * ep / (gain * tp * tp)
    maxd = drv[D_MAXD]
    if dcmd > maxd:
        dcmd = maxd
    elif dcmd < -maxd:
        dcmd = -maxd
    return dcmd


@njit(cache=True)
def closed_loop_rhs(y, ps, pa, mu, vt, drv, gtab, road, x0, dx, pyv, psl, n, dy, aux, wk, piv):
    """Full closed-loop derivative: preview driver (docs/roll_model.md#steering-and-driver) + steering lag + vehicle.

    ``vt`` (the target speed) is not read here: the vehicle reads ``drv[D_VT]``; the driver
    previews at the present speed ``y[S_U]``.
    """
    u = y[S_U]
    fr = _rear_frame(y, ps, drv, road)
    sr = drv[D_SR]
    xt = _path_error(sr, fr[2], fr[7], x0, dx, pyv, psl, n)
    maxd = drv[D_MAXD]
    if drv[D_LAW] == 1.0:
        dcmd = drv[D_HOLD]
        ep = xt
    else:
        ep = _single_point_error(y, ps, u, drv, road, fr, x0, dx, pyv, psl, n)
        dcmd = _single_point_command(u, drv, gtab, ep)
    delta = y[S_DEL]
    rate = (dcmd - delta) / drv[D_TAU]
    maxr = drv[D_MAXR]
    if rate > maxr:
        rate = maxr
    elif rate < -maxr:
        rate = -maxr
    if (delta >= maxd and rate > 0.0) or (delta <= -maxd and rate < 0.0):
        rate = 0.0
    mech_rhs(y, delta, ps, pa, mu, drv, dy, aux, wk, piv)
    dy[S_DEL] = rate
    aux[X_DEL] = delta
    aux[X_DCMD] = dcmd
    aux[X_EP] = ep
    aux[X_XT] = xt
    aux[X_XL] = sr
    aux[X_OFF] = fr[2]


@njit(cache=True)
def _curved_preview(fr, u, drv, gtab, kw, road, x0, dx, pyv, psl, n):
    """``sum_i Kw_i (w_i - y_r)`` on a curved road, in the local frame ``fr`` at the rear axle.

    w_i is the local ordinate of the mapped path point P(s) = C(s) + d(s) n(s) whose local
    abscissa is a_r + i u dt_c (a_r, y_r the rear axle's local coordinates): one Newton step
    per point from a predictor (the previous point's station plus the step over dxi/ds), with
    the ordinate corrected to first order; on a 600-m arc the abscissa error after the step is
    ~1e-10 m.
    """
    cx = fr[3]
    cy = fr[4]
    c = fr[5]
    sn = fr[6]
    yr = fr[2]
    rs0 = drv[D_RS0]
    rds = drv[D_RDS]
    rn = int(drv[D_RN])
    step = u * drv[D_DTC]
    s = fr[0] + fr[1]
    acc = 0.0
    for i in range(int(drv[D_NW])):
        qx, qy, qc, qs, qk = _road_at(s, road, rs0, rds, rn)
        dp, sl = _path_eval(s, x0, dx, pyv, psl, n)
        f1 = 1.0 - qk * dp
        tx = qc * f1 - qs * sl  # dP/ds
        ty = qs * f1 + qc * sl
        ex = qx - qs * dp - cx
        ey = qy + qc * dp - cy
        fp = c * tx + sn * ty
        dsn = -(c * ex + sn * ey - (fr[1] + i * step)) / fp
        acc += gtab[kw + i] * (-sn * ex + c * ey + (-sn * tx + c * ty) * dsn - yr)
        s += dsn + step / fp
    return acc


@njit(cache=True)
def _feedforward_curvature(u, drv, road, x0, dx, pyv, psl, n):
    """Path curvature kappa / (1 - kappa d) of the road at D_FFT seconds ahead of the rear axle."""
    s = drv[D_SR] + u * drv[D_FFT]
    _qx, _qy, _qc, _qs, kap = _road_at(s, road, drv[D_RS0], drv[D_RDS], int(drv[D_RN]))
    dp, _sl = _path_eval(s, x0, dx, pyv, psl, n)
    return kap / (1.0 - kap * dp)


@njit(cache=True)
def lq_command(y, ps, vt, drv, gtab, road, x0, dx, pyv, psl, n):
    """LQ optimal-preview steering command (road wheel, rad) at state ``y``.

    ``delta_cmd = -Kx . x - sum_i Kw_i (w_i - y_r) + kappa (c1 + c2 |kappa|)`` in the local road
    frame at the rear-axle centre (docs/roll_model.md#driver-on-curved-roads): x the LQ_STATES
    with the heading relative to the road tangent, w_i the path's ordinates at local abscissae
    a_r + i u dt_c, (a_r, y_r) the rear axle; on a curved road the last term is the steady
    curvature feed-forward at the path curvature kappa. On a straight road the frame is the
    road's own and there is no feed-forward. The preview points are spaced at the present
    speed ``y[S_U]`` (the gains are those of the target speed ``vt``, chosen by the caller).
    """
    u = y[S_U]
    fr = _rear_frame(y, ps, drv, road)
    psi = y[S_PSI]
    cp = math.cos(psi)
    sp = math.sin(psi)
    k0 = int(drv[D_NG])
    d = -gtab[k0] * math.atan2(sp * fr[5] - cp * fr[6], cp * fr[5] + sp * fr[6])
    for j in range(1, NKX):
        d -= gtab[k0 + j] * y[LQ_STATES[j]]
    nw = int(drv[D_NW])
    kw = k0 + NKX
    if drv[D_RFLAT] == 1.0:
        step = u * drv[D_DTC]
        xl = fr[0] + fr[1]
        yl = fr[2]
        for i in range(nw):
            yp, _sl = _path_eval(xl + i * step, x0, dx, pyv, psl, n)
            d -= gtab[kw + i] * (yp - yl)
    else:
        d -= _curved_preview(fr, u, drv, gtab, kw, road, x0, dx, pyv, psl, n)
        kap = _feedforward_curvature(u, drv, road, x0, dx, pyv, psl, n)
        d += kap * (gtab[kw + nw] + gtab[kw + nw + 1] * abs(kap))
    maxd = drv[D_MAXD]
    if d > maxd:
        d = maxd
    elif d < -maxd:
        d = -maxd
    return d


@njit(cache=True)
def _ol_delta(t, olt0, oldt, olv):
    """Open-loop road-wheel angle: linear interpolation of a uniform table, held at the ends."""
    nv = olv.shape[0]
    s = (t - olt0) / oldt
    if s <= 0.0:
        return olv[0]
    if s >= nv - 1:
        return olv[nv - 1]
    k = int(s)
    return olv[k] + (s - k) * (olv[k + 1] - olv[k])


@njit(cache=True)
def _rhs(mode, t, y, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, olt0, oldt, olv, dy, aux, wk, piv):
    if mode == 0:
        closed_loop_rhs(y, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, dy, aux, wk, piv)
    else:
        d = _ol_delta(t, olt0, oldt, olv)
        mech_rhs(y, d, ps, pa, mu, drv, dy, aux, wk, piv)
        dy[S_DEL] = 0.0
        aux[X_DCMD] = d
        aux[X_DEL] = d
        aux[X_EP] = 0.0
        fr = _rear_frame(y, ps, drv, road)
        aux[X_XT] = _path_error(drv[D_SR], fr[2], fr[7], x0, dx, pyv, psl, n)
        aux[X_XL] = drv[D_SR]
        aux[X_OFF] = fr[2]


@njit(cache=True)
def rk4_step(mode, t, y, dt, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, olt0, oldt, olv,
             k1, k2, k3, k4, ytmp, aux, auxtmp, wk, piv):
    """One classical RK4 step in place; ``k1``/``aux`` must already hold f(t, y) (see ``run_one``)."""
    h2 = 0.5 * dt
    for j in range(NS):
        ytmp[j] = y[j] + h2 * k1[j]
    _rhs(mode, t + h2, ytmp, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, olt0, oldt, olv, k2, auxtmp, wk, piv)
    for j in range(NS):
        ytmp[j] = y[j] + h2 * k2[j]
    _rhs(mode, t + h2, ytmp, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, olt0, oldt, olv, k3, auxtmp, wk, piv)
    for j in range(NS):
        ytmp[j] = y[j] + dt * k3[j]
    _rhs(mode, t + dt, ytmp, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, olt0, oldt, olv, k4, auxtmp, wk, piv)
    for j in range(NS):
        y[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def _check(mode, y, aux):
    """Terminal-event code of a state (0 = fine)."""
    for j in range(NS):
        if not math.isfinite(y[j]):
            return ST_DIVERGED
    for j in range(NX):
        if not math.isfinite(aux[j]):
            return ST_DIVERGED
    if abs(aux[X_LTRT]) >= LIFT_LTR or abs(y[S_PHI2]) > ROLL_PHI2_MAX:
        return ST_ROLLOVER
    if abs(y[S_GAM]) > JACKKNIFE_GAMMA:
        return ST_JACKKNIFE
    if mode == 0 and abs(aux[X_XT]) > OFFPATH_MAX:
        return ST_OFFPATH
    return ST_OK


@njit(cache=True, inline="always")  # inlined in numba's IR: the same code as the ten blocks written out
def _keep_max(summ, m, value):
    """``summ[m] = max(summ[m], value)``: one running maximum of the run summary."""
    if value > summ[m]:
        summ[m] = value


@njit(cache=True)
def _update_summary(summ, y, aux, t):
    """Fold the outputs of one step at time ``t`` into the run's maxima and event flags."""
    _keep_max(summ, M_LTR1, abs(aux[X_LTR1]))
    _keep_max(summ, M_LTR2, abs(aux[X_LTR2]))
    _keep_max(summ, M_LTRT, abs(aux[X_LTRT]))
    _keep_max(summ, M_LTRREAR, abs(aux[X_LTRA + NAX - 1]))
    _keep_max(summ, M_LTRNS, abs(aux[X_LTRNS]))
    _keep_max(summ, M_XT, abs(aux[X_XT]))
    _keep_max(summ, M_AY1, abs(aux[X_AY1]))
    _keep_max(summ, M_AY2, abs(aux[X_AY2]))
    _keep_max(summ, M_GAM, abs(y[S_GAM]))
    _keep_max(summ, M_DEL, abs(aux[X_DEL]))
    _keep_max(summ, M_UTIL, aux[X_UTIL])
    _keep_max(summ, M_DEC, -aux[X_AX])
    if aux[X_UTIL] >= SAT_UTIL:
        summ[M_SAT] = 1.0
    if summ[M_LIFT] == 0.0:
        for i in range(NAX):
            if abs(aux[X_LTRA + i]) >= LIFT_LTR:
                summ[M_LIFT] = 1.0
                summ[M_TLIFT] = t
                break


@njit(cache=True)
def run_one(mode, y, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, olt0, oldt, olv,
            dt, nsteps, rec_every, series, summ):
    """Integrate one run for ``nsteps`` RK4 steps from state ``y`` (modified in place).

    Records ``[state, aux]`` every ``rec_every`` steps into ``series`` (if it has rows) and the
    run's maxima into ``summ``; stops at the first terminal event. Returns the status code.
    """
    k1 = np.empty(NS)
    k2 = np.empty(NS)
    k3 = np.empty(NS)
    k4 = np.empty(NS)
    ytmp = np.empty(NS)
    aux = np.zeros(NX)
    auxtmp = np.zeros(NX)
    wk = np.zeros((WK_ROWS, WK_N))
    piv = np.zeros(WK_N, dtype=np.int64)
    nrec = series.shape[0]
    every = max(int(round(drv[D_TCTRL] / dt)), 1)
    drv[D_VT] = u
    for j in range(NM):
        summ[j] = 0.0
    summ[M_TLIFT] = np.nan
    status = ST_OK
    t = 0.0
    k = 0
    for k in range(nsteps + 1):
        t = k * dt
        if drv[D_BDEC] > 0.0 and t >= drv[D_BT0] - 1e-9:  # the run's brake demand starts: held from here on
            drv[D_LMODE] = 1.0
            drv[D_BCMD] = drv[D_BDEC]
        if mode == 0 and drv[D_LAW] == 1.0 and k % every == 0:
            drv[D_HOLD] = lq_command(y, ps, u, drv, gtab, road, x0, dx, pyv, psl, n)
        # k1 = f(t, y) also gives the outputs at (t, y)
        _rhs(mode, t, y, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, olt0, oldt, olv, k1, aux, wk, piv)
        status = _check(mode, y, aux)
        if status == ST_DIVERGED:
            break
        _update_summary(summ, y, aux, t)
        if rec_every > 0 and k % rec_every == 0:
            r = k // rec_every
            if r < nrec:
                for j in range(NS):
                    series[r, j] = y[j]
                for j in range(NX):
                    series[r, NS + j] = aux[j]
        if status != ST_OK or k == nsteps:
            break
        rk4_step(mode, t, y, dt, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, olt0, oldt, olv,
                 k1, k2, k3, k4, ytmp, aux, auxtmp, wk, piv)
    summ[M_TEND] = t
    summ[M_STEPS] = k
    return status


@njit(cache=True, parallel=True)
def run_batch(mode, y0, ps, pa, mu, u, drv, gtab, roads, ridx, x0, dx, pyv, psl, n, olt0, oldt, olv,
              dt, nsteps, rec_every, series, summ, status):
    """``run_one`` for every run (rows of the per-run arrays), in parallel over runs.

    ``roads`` is a bank of road tables ``(roads, NR, samples)``; run i follows ``roads[ridx[i]]``.
    """
    nr = y0.shape[0]
    for i in prange(nr):
        y = y0[i].copy()
        status[i] = run_one(mode, y, ps[i], pa[i], mu[i], u[i], drv[i], gtab[i], roads[ridx[i]], x0[i], dx[i],
                            pyv[i], psl[i], n[i], olt0, oldt, olv[i], dt, nsteps, rec_every, series[i], summ[i])


@njit(cache=True)
def advance_one(y, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, dt, nsub, aux, summ):
    """``nsub`` closed-loop RK4 substeps of one vehicle (the SUMO loop); ``aux`` holds the final outputs.

    Returns the status code after the last substep (the caller stops on a terminal event).
    """
    k1 = np.empty(NS)
    k2 = np.empty(NS)
    k3 = np.empty(NS)
    k4 = np.empty(NS)
    ytmp = np.empty(NS)
    auxtmp = np.zeros(NX)
    wk = np.zeros((WK_ROWS, WK_N))
    piv = np.zeros(WK_N, dtype=np.int64)
    olv = np.zeros(1)
    status = ST_OK
    every = max(int(round(drv[D_TCTRL] / dt)), 1)
    drv[D_VT] = u
    for isub in range(nsub):
        if drv[D_LAW] == 1.0 and isub % every == 0:
            drv[D_HOLD] = lq_command(y, ps, u, drv, gtab, road, x0, dx, pyv, psl, n)
        closed_loop_rhs(y, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, k1, aux, wk, piv)
        rk4_step(0, 0.0, y, dt, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, 0.0, 1.0, olv,
                 k1, k2, k3, k4, ytmp, aux, auxtmp, wk, piv)
    if drv[D_LAW] == 1.0:
        drv[D_HOLD] = lq_command(y, ps, u, drv, gtab, road, x0, dx, pyv, psl, n)
    closed_loop_rhs(y, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, k1, aux, wk, piv)
    status = _check(0, y, aux)
    _update_summary(summ, y, aux, 0.0)
    return status


@njit(cache=True)
def steady_residual(x, delta, ps, pa, mu, u):
    """Residual of the steady turn: x = [v1, r1, gamma, phi1, phi2, phi_u(5), zeta(5)] (r2 = r1, rates zero).

    Residual: [dv1, dr1, dr2, ddphi1, ddphi2, ddphi_u(5), dzeta(5)]. At speed ``u`` with the
    speed held: the drive force and the pitch load changes are set to their steady values (a
    fixed point of three passes; they act on the lateral rows only through the combined slip
    and the loads, weakly). Returns ``(residual, aux, y)`` with ``y`` the full state.
    """
    y = np.zeros(NS)
    y[S_V1] = x[0]
    y[S_R1] = x[1]
    y[S_R2] = x[1]
    y[S_GAM] = x[2]
    y[S_PHI1] = x[3]
    y[S_PHI2] = x[4]
    y[S_U] = u
    for i in range(NAX):
        y[S_PHIU + i] = x[5 + i]
        y[S_ZETA + i] = x[10 + i]
    dy = np.zeros(NS)
    aux = np.zeros(NX)
    drv = np.zeros(ND)
    drv[D_VT] = u
    wk = np.zeros((WK_ROWS, WK_N))
    piv = np.zeros(WK_N, dtype=np.int64)
    for _ in range(3):
        mech_rhs(y, delta, ps, pa, mu, drv, dy, aux, wk, piv)
        y[S_FD] = aux[X_FDC]
        y[S_DNF] += ps[P_TAUP] * dy[S_DNF]
        y[S_DNK] += ps[P_TAUP] * dy[S_DNK]
    drv[D_LMODE] = 2.0  # the last pass with du = 0 exactly (the fixed point's tiny remainder by the external force)
    mech_rhs(y, delta, ps, pa, mu, drv, dy, aux, wk, piv)
    out = np.empty(15)
    out[0] = dy[S_V1]
    out[1] = dy[S_R1]
    out[2] = dy[S_R2]
    out[3] = dy[S_DPHI1]
    out[4] = dy[S_DPHI2]
    for i in range(NAX):
        out[5 + i] = dy[S_DPHIU + i]
        out[10 + i] = dy[S_ZETA + i]
    return out, aux, y
