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

* state ``y`` (``NS`` = 27): X1, Y1 (O_1 in the world), psi1, gamma = psi1 - psi2, v1, r1, r2,
  phi1, dphi1, phi2, dphi2, delta (road-wheel angle, the steering actuator state), then per
  axle (steer, drive 1, drive 2, trailer 1, trailer 2) the axle roll angles phi_u (``S_PHIU``),
  their rates (``S_DPHIU``) and the relaxed tyre slips zeta = tan(alpha') (``S_ZETA``);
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

RHS algorithm: the loads (from phi_u) and the tyre forces (from zeta) are functions of the
state, so one pass is exact: tyres, then the linear system in the 12 accelerations
``[dv1, dr1, dr2, ddphi1, ddphi2, Fhx, Fhy, ddphi_u(5)]``. Each axle row holds only its own
``ddphi_u``, so the axles are eliminated first (a Schur complement onto the 7x7 system of the
units, LU-factorised once per RHS call) and back-substituted.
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
NS = 27

# ----------------------------------------------------------------------------- scalar params
(P_M1, P_MS1, P_HS1, P_IZ1, P_IXS1, P_J1, P_C, P_HC1, P_WK, P_M2, P_MS2, P_HS2, P_IZ2, P_IXS2,
 P_J2, P_E, P_K5, P_C5, P_G, P_XR, P_L2, P_FZN, P_CDEG, P_FLOOR, P_DXS1, P_DXS2) = range(26)
NP = 26
# ----------------------------------------------------------------------------- axle params
# A_IU: roll inertia of the axle about its roll centre (I_u + m_u e^2); A_E: e = h_r - h_u;
# A_SIG: tyre relaxation length
(A_X, A_UNIT, A_T, A_N, A_K, A_C, A_HR, A_MU, A_HU, A_KT, A_CC, A_KMU, A_WS, A_FZ0, A_IU, A_E, A_SIG) = range(17)
NA = 17
# ----------------------------------------------------------------------------- driver params
(D_TP, D_TAU, D_MAXD, D_MAXR, D_GV0, D_GDV, D_XP, D_LAW, D_DTC, D_NW, D_NG, D_HOLD, D_TCTRL,
 D_RS0, D_RDS, D_RN, D_RFLAT, D_SR, D_FFT) = range(19)
ND = 19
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
NX = 38

WK_ROWS = 14  # scratch rows: 0-6 the 7x7 matrix, then slip, Fy, dFz, b, z, axle moments, roll-centre accelerations
ST_OK, ST_DIVERGED, ST_ROLLOVER, ST_JACKKNIFE, ST_OFFPATH = 0, 1, 2, 3, 4
# terminal-event limits (docs/roll_model.md#ltr-and-flags)
LIFT_LTR = 0.99  # |LTR| at which a wheel (side) counts as lifted
ROLL_PHI2_MAX = 0.25  # trailer roll angle treated as rollover [rad]
JACKKNIFE_GAMMA = 0.5235987755982988  # 30 deg [rad]
OFFPATH_MAX = 3.0  # cross-track error treated as loss of control [m]

# summary columns of a run
(M_LTR1, M_LTR2, M_LTRT, M_LTRREAR, M_LTRNS, M_XT, M_AY1, M_AY2, M_GAM, M_DEL, M_UTIL,
 M_LIFT, M_TLIFT, M_SAT, M_TEND, M_STEPS) = range(16)
NM = 16
SAT_UTIL = 0.95  # utilisation above which a tyre side counts as saturated [-]


@njit(cache=True, inline="always")
def _fiala(z, fzt, cc, mu, kmu, cdeg, floor, inv_fzn):
    """Brush/Fiala lateral force per tyre for z = tan(slip), load fzt; returns (F, utilisation).

    Written with q = C_alpha / (3 mu_t Fz) so that one division serves the whole law:
    F = C_alpha z (1 - q |z| + q^2 z^2 / 3) for q |z| < 1, else mu_t Fz sign(z);
    utilisation |F| / (mu_t Fz) = 3 q |z| (1 - q |z| + q^2 z^2 / 3).
    """
    if fzt <= 0.0:
        return 0.0, 0.0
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
        return 0.0, 1.0
    q = ca / (3.0 * fmax)
    az = abs(z)
    qz = q * az
    if qz < 1.0:
        shape = 1.0 - qz + qz * qz / 3.0
        return ca * z * shape, 3.0 * qz * shape
    if z > 0.0:
        return fmax, 1.0
    return -fmax, 1.0


@njit(cache=True, inline="always")
def _lu(a, piv):
    """In-place LU with partial pivoting of a 7x7 matrix (sign-symmetric: mirrored inputs give mirrored outputs)."""
    n = 7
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
    n = 7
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
    """The 7x7 Newton-Euler matrix of the units (docs/roll_model.md#equations-of-motion) in z = [dv1, dr1, dr2, ddphi1, ddphi2, Fhx, Fhy]."""
    c = ps[P_C]
    e = ps[P_E]
    hc1 = ps[P_HC1]
    m2 = ps[P_M2]
    ms1h = ps[P_MS1] * ps[P_HS1]
    ms2h = ps[P_MS2] * ps[P_HS2]
    for i in range(7):
        for j in range(7):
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
    # E4 trailer longitudinal: m2 (a_u2 - sg dw - v2 r2) = -(cg Fhx - sg Fhy)
    am[3, 0] = -m2 * sg
    am[3, 1] = m2 * sg * c
    am[3, 3] = m2 * sg * hc1
    am[3, 5] = cg
    am[3, 6] = -sg
    # E5 trailer lateral: m2 (a_v2 + cg dw - e dr2 + u2 r2) - ms2h ddphi2 = Fy4 + Fy5 - (sg Fhx + cg Fhy)
    am[4, 0] = m2 * cg
    am[4, 1] = -m2 * cg * c
    am[4, 2] = -m2 * e
    am[4, 3] = -m2 * cg * hc1
    am[4, 4] = -ms2h
    am[4, 5] = sg
    am[4, 6] = cg
    # E6 trailer yaw: Iz2 dr2 - J2 ddphi2 = x4 Fy4 + x5 Fy5 - e (sg Fhx + cg Fhy)
    am[5, 2] = ps[P_IZ2]
    am[5, 4] = -ps[P_J2]
    am[5, 5] = e * sg
    am[5, 6] = e * cg
    # E7 trailer roll: (Ixs2 + ms2 hs2^2) ddphi2 - ms2h (cg dw - e dr2 + a_v2 + u2 r2) - J2 dr2 = ...
    am[6, 0] = -ms2h * cg
    am[6, 1] = ms2h * cg * c
    am[6, 2] = ms2h * e - ps[P_J2]
    am[6, 3] = ms2h * cg * hc1
    am[6, 4] = ps[P_IXS2] + ms2h * ps[P_HS2]


@njit(cache=True, inline="always")
def _roll_centre_acc(i, ps, pa, cg, j):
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
    return 0.0


@njit(cache=True, inline="always")
def _eliminate_axles(am, bb, ps, pa, cg, rax, a0):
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
        for j in range(5):
            aij = _roll_centre_acc(i, ps, pa, cg, j)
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
def _tyres(y, ps, pa, mu, cd, fy, dfz):
    """Axle loads from the axle roll (tyre springs, lift saturation) and Fiala forces at the relaxed slips.

    Returns the largest friction utilisation.
    """
    fzn = 1.0 / ps[P_FZN]
    util = 0.0
    for i in range(NAX):
        half = 0.5 * pa[i, A_FZ0]
        d = 0.5 * pa[i, A_KT] * pa[i, A_T] * y[S_PHIU + i]
        if d >= half:
            d = half
        elif d <= -half:
            d = -half
        dfz[i] = d
        n = pa[i, A_N]
        z = y[S_ZETA + i]
        fr, ur = _fiala(z, (half + d) / n, pa[i, A_CC], mu, pa[i, A_KMU], ps[P_CDEG], ps[P_FLOOR], fzn)
        fl, ul = _fiala(z, (half - d) / n, pa[i, A_CC], mu, pa[i, A_KMU], ps[P_CDEG], ps[P_FLOOR], fzn)
        f = n * (fl + fr)
        if i == 0:
            f *= cd
        fy[i] = f
        util = max(util, ur, ul)
    return util


@njit(cache=True, inline="always")
def _axle_moments(y, ps, pa, fy, dfz, rax):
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
        gg = pa[i, A_WS] * pa[i, A_HR] + pa[i, A_MU] * g * pa[i, A_HU]
        rax[i] = pa[i, A_HR] * fy[i] + m + gg * pu - pa[i, A_T] * dfz[i]
        if i < 3:
            ms_1 += m
        else:
            ms_2 += m
    return ms_1, ms_2


@njit(cache=True, inline="always")
def _outputs(y, ps, pa, u, zz, ay1, ay2, dfz, fy, util, u2, aux):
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
        fz0 = pa[i, A_FZ0]
        aux[X_LTRA + i] = 2.0 * dfz[i] / fz0
        aux[X_FZL + i] = 0.5 * fz0 - dfz[i]
        aux[X_FZR + i] = 0.5 * fz0 + dfz[i]
        aux[X_FY + i] = fy[i]
        if i < 3:
            s1 += 2.0 * dfz[i]
            n1 += fz0
        else:
            s2 += 2.0 * dfz[i]
            n2 += fz0
    aux[X_LTR1] = s1 / n1
    aux[X_LTR2] = s2 / n2
    aux[X_LTRT] = (s1 + s2) / (n1 + n2)
    aux[X_LTRNS] = (s1 - 2.0 * dfz[0] + s2) / (n1 - pa[0, A_FZ0] + n2)
    aux[X_UTIL] = util
    aux[X_FHX] = zz[5]
    aux[X_FHY] = zz[6]
    aux[X_U2] = u2


@njit(cache=True)
def mech_rhs(y, delta, ps, pa, mu, u, dy, aux, wk, piv):
    """Mechanical and kinematic derivatives (all states but delta) for road-wheel angle ``delta``; fills ``aux``.

    ``u`` is the tractor forward speed [m/s], ``mu`` the road friction. ``wk`` (float, shape
    (WK_ROWS, 7)) and ``piv`` (int, 7) are scratch space, preallocated by the caller so that the
    RHS allocates nothing.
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
    cg = math.cos(y[S_GAM])
    sg = math.sin(y[S_GAM])
    gdot = r1 - r2
    w = y[S_V1] - c * r1 - hc1 * y[S_DPHI1]  # fifth-wheel lateral velocity, tractor axes
    u2 = u * cg - w * sg  # trailer O_2 velocity, trailer axes
    v2 = u * sg + w * cg - ps[P_E] * r2
    a_u2 = -(u * sg + w * cg) * gdot  # velocity-dependent parts of du2/dt, dv2/dt
    a_v2 = (u * cg - w * sg) * gdot
    # ---- kinematics
    cp = math.cos(y[S_PSI])
    sp = math.sin(y[S_PSI])
    dy[S_X] = u * cp - y[S_V1] * sp
    dy[S_Y] = u * sp + y[S_V1] * cp
    dy[S_PSI] = r1
    dy[S_GAM] = gdot
    dy[S_PHI1] = y[S_DPHI1]
    dy[S_PHI2] = y[S_DPHI2]
    zt = wk[7]
    fy = wk[8]
    dfz = wk[9]
    bb = wk[10]
    zz = wk[11]
    rax = wk[12]
    # ---- tyres: relaxation of the slips, forces at the relaxed slips and the axle loads
    _slips(y, delta, pa, u, v2, u2, zt)
    for i in range(NAX):
        ua = u if i < 3 else u2
        dy[S_ZETA + i] = ua / pa[i, A_SIG] * (zt[i] - y[S_ZETA + i])
        dy[S_PHIU + i] = y[S_DPHIU + i]
    util = _tyres(y, ps, pa, mu, math.cos(delta), fy, dfz)
    ms_1, ms_2 = _axle_moments(y, ps, pa, fy, dfz, rax)
    m5 = ps[P_K5] * (y[S_PHI1] - y[S_PHI2]) + ps[P_C5] * (y[S_DPHI1] - y[S_DPHI2])
    # ---- the linear system: units, with the axles eliminated
    bb[0] = fy[0] + fy[1] + fy[2] - m1 * u * r1
    bb[1] = pa[0, A_X] * fy[0] + pa[1, A_X] * fy[1] + pa[2, A_X] * fy[2]
    bb[2] = ms1h * u * r1 + (ms1h * g + ps[P_WK] * hc1) * y[S_PHI1] - ms_1 - m5
    bb[3] = -m2 * (a_u2 - v2 * r2)
    bb[4] = fy[3] + fy[4] - m2 * (a_v2 + u2 * r2)
    bb[5] = pa[3, A_X] * fy[3] + pa[4, A_X] * fy[4]
    bb[6] = ms2h * (a_v2 + u2 * r2) + ms2h * g * y[S_PHI2] - ms_2 + m5
    a0 = wk[13]  # constant part of the roll-centre accelerations
    for i in range(NAX):
        a0[i] = u * r1 if i < 3 else a_v2 + u2 * r2
    am = wk[0:7]
    _unit_matrix(am, ps, cg, sg)
    _eliminate_axles(am, bb, ps, pa, cg, rax, a0)
    _lu(am, piv)
    _lu_solve(am, piv, bb, zz)
    # ---- back-substitution of the axle roll accelerations
    for i in range(NAX):
        acc = a0[i]
        for j in range(5):
            acc += _roll_centre_acc(i, ps, pa, cg, j) * zz[j]
        dy[S_DPHIU + i] = (rax[i] - pa[i, A_MU] * pa[i, A_E] * acc) / pa[i, A_IU]
    dy[S_V1] = zz[0]
    dy[S_R1] = zz[1]
    dy[S_R2] = zz[2]
    dy[S_DPHI1] = zz[3]
    dy[S_DPHI2] = zz[4]
    ay1 = zz[0] + u * r1
    ay2 = a_v2 + cg * (zz[0] - c * zz[1] - hc1 * zz[3]) - ps[P_E] * zz[2] + u2 * r2
    _outputs(y, ps, pa, u, zz, ay1, ay2, dfz, fy, util, u2, aux)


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


@njit(cache=True, inline="always")
def _road_at(s, road, rs0, rds, rn):
    """(x, y, cos theta, sin theta, kappa) of the road at station ``s``.

    Position: cubic Hermite between the samples with the sampled headings as tangents (a 0.5-m
    table of a 600-m arc is exact to ~1e-10 m); tangent and curvature: linear. Beyond the ends
    the road continues straight along its end tangent.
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
    return x, y, c0 + t * (c1 - c0), s0 + t * (s1 - s0), kap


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


@njit(cache=True, inline="always")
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


@njit(cache=True, inline="always")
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
def closed_loop_rhs(y, ps, pa, mu, u, drv, gtab, road, x0, dx, pyv, psl, n, dy, aux, wk, piv):
    """Full closed-loop derivative: preview driver (docs/roll_model.md#steering-and-driver) + steering lag + vehicle."""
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
    mech_rhs(y, delta, ps, pa, mu, u, dy, aux, wk, piv)
    dy[S_DEL] = rate
    aux[X_DEL] = delta
    aux[X_DCMD] = dcmd
    aux[X_EP] = ep
    aux[X_XT] = xt
    aux[X_XL] = sr
    aux[X_OFF] = fr[2]


@njit(cache=True, inline="always")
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


@njit(cache=True, inline="always")
def _feedforward_curvature(u, drv, road, x0, dx, pyv, psl, n):
    """Path curvature kappa / (1 - kappa d) of the road at D_FFT seconds ahead of the rear axle."""
    s = drv[D_SR] + u * drv[D_FFT]
    _qx, _qy, _qc, _qs, kap = _road_at(s, road, drv[D_RS0], drv[D_RDS], int(drv[D_RN]))
    dp, _sl = _path_eval(s, x0, dx, pyv, psl, n)
    return kap / (1.0 - kap * dp)


@njit(cache=True)
def lq_command(y, ps, u, drv, gtab, road, x0, dx, pyv, psl, n):
    """LQ optimal-preview steering command (road wheel, rad) at state ``y``.

    ``delta_cmd = -Kx . x - sum_i Kw_i (w_i - y_r) + kappa (c1 + c2 |kappa|)`` in the local road
    frame at the rear-axle centre (docs/roll_model.md#driver-on-curved-roads): x the LQ_STATES
    with the heading relative to the road tangent, w_i the path's ordinates at local abscissae
    a_r + i u dt_c, (a_r, y_r) the rear axle; on a curved road the last term is the steady
    curvature feed-forward at the path curvature kappa. On a straight road the frame is the
    road's own and there is no feed-forward.
    """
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
        mech_rhs(y, d, ps, pa, mu, u, dy, aux, wk, piv)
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


@njit(cache=True)
def _update_summary(summ, y, aux, t):  # noqa: C901 - legacy, see tests/test_code_style.py
    a = abs(aux[X_LTR1])
    if a > summ[M_LTR1]:
        summ[M_LTR1] = a
    a = abs(aux[X_LTR2])
    if a > summ[M_LTR2]:
        summ[M_LTR2] = a
    a = abs(aux[X_LTRT])
    if a > summ[M_LTRT]:
        summ[M_LTRT] = a
    a = abs(aux[X_LTRA + NAX - 1])
    if a > summ[M_LTRREAR]:
        summ[M_LTRREAR] = a
    a = abs(aux[X_LTRNS])
    if a > summ[M_LTRNS]:
        summ[M_LTRNS] = a
    a = abs(aux[X_XT])
    if a > summ[M_XT]:
        summ[M_XT] = a
    a = abs(aux[X_AY1])
    if a > summ[M_AY1]:
        summ[M_AY1] = a
    a = abs(aux[X_AY2])
    if a > summ[M_AY2]:
        summ[M_AY2] = a
    a = abs(y[S_GAM])
    if a > summ[M_GAM]:
        summ[M_GAM] = a
    a = abs(aux[X_DEL])
    if a > summ[M_DEL]:
        summ[M_DEL] = a
    if aux[X_UTIL] > summ[M_UTIL]:
        summ[M_UTIL] = aux[X_UTIL]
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
    wk = np.zeros((WK_ROWS, 7))
    piv = np.zeros(7, dtype=np.int64)
    nrec = series.shape[0]
    every = max(int(round(drv[D_TCTRL] / dt)), 1)
    for j in range(NM):
        summ[j] = 0.0
    summ[M_TLIFT] = np.nan
    status = ST_OK
    t = 0.0
    k = 0
    for k in range(nsteps + 1):
        t = k * dt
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
    wk = np.zeros((WK_ROWS, 7))
    piv = np.zeros(7, dtype=np.int64)
    olv = np.zeros(1)
    status = ST_OK
    every = max(int(round(drv[D_TCTRL] / dt)), 1)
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

    Residual: [dv1, dr1, dr2, ddphi1, ddphi2, ddphi_u(5), dzeta(5)].
    """
    y = np.zeros(NS)
    y[S_V1] = x[0]
    y[S_R1] = x[1]
    y[S_R2] = x[1]
    y[S_GAM] = x[2]
    y[S_PHI1] = x[3]
    y[S_PHI2] = x[4]
    for i in range(NAX):
        y[S_PHIU + i] = x[5 + i]
        y[S_ZETA + i] = x[10 + i]
    dy = np.zeros(NS)
    aux = np.zeros(NX)
    mech_rhs(y, delta, ps, pa, mu, u, dy, aux, np.zeros((WK_ROWS, 7)), np.zeros(7, dtype=np.int64))
    out = np.empty(15)
    out[0] = dy[S_V1]
    out[1] = dy[S_R1]
    out[2] = dy[S_R2]
    out[3] = dy[S_DPHI1]
    out[4] = dy[S_DPHI2]
    for i in range(NAX):
        out[5 + i] = dy[S_DPHIU + i]
        out[10 + i] = dy[S_ZETA + i]
    return out, aux
