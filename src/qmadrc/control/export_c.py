"""The scenario's controller as a dependency-free C99 module (``qmadrc export-c``).

:func:`export` writes ``qmadrc_controller.h``, ``qmadrc_controller.c`` and ``replay.c``: the
controller the compiled loop runs per control period (:func:`qmadrc.sim.engine._build`), ported
operation for operation in the same order, so that the double build's commands are the
simulation's bit for bit (tests/test_export_c.py checks it through ctypes against the compiled
plant):

1. the outputs y (phi, theta, psi, z) from the twelve measurements;
2. the altitude input gain b = BSCALE G(z) cos(phi) cos(theta) / m of the controller's model
   (roll, pitch and yaw gains are constants of the model);
3. for a mission, the position loop (:func:`qmadrc.control.position.command`, at every
   ``MIS_EVERY``-th period, its roll and pitch set-points held between);
4. the observers' correction (:func:`qmadrc.control.adrc.eso_correct`);
5. the kind's ``command`` (adrc, pd, pid, off);
6. the mixer (:func:`qmadrc.model.plant.mix`): rotor speeds and the inputs they give;
7. the kind's ``after`` (pid's anti-windup);
8. the observers' prediction with b Ua (:func:`qmadrc.control.adrc.eso_predict`).

Constants are written as Python's ``repr`` of each double (the shortest decimal that rounds
back to it), so the double build holds the packed values exactly. docs/export.md is the
integration note.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..blocks import _layout as L
from ..blocks.channels import INPUT, STATE
from ..errors import ScenarioError
from . import kinds as controllers
from .kinds import base
from .kinds import off as _off
from .kinds import pid as _pid

FILES = ("qmadrc_controller.h", "qmadrc_controller.c", "replay.c")


def refusals(scenario, cp) -> list[str]:
    """What in ``scenario`` the exported module cannot carry, each with its reason ([] if nothing).

    Parameters
    ----------
    scenario : qmadrc.config.scenario.Scenario
        The scenario.
    cp : qmadrc.sim.engine.Compiled
        Its compile.

    Returns
    -------
    list of str
    """
    out = []
    kind = scenario.controller.kind
    if not controllers.builtin(kind):
        out.append(f"controller.kind = {kind!r} is a plug-in kind (Python code): only the built-in kinds "
                   f"adrc, pd, pid and off are exported")
    if cp.P[L.ARM_ON] != 0.0 and cp.P[L.ARM_FF] != 0.0:
        out.append("the arm's feed-forward (arm.feedforward) changes the controller's model of the vehicle "
                   "during the run from the arm's programme; the module's model is constant (set the "
                   "feed-forward off to export)")
    return out


def _c(v) -> str:
    """A C literal of the double ``v``, exact (repr: the shortest decimal that reads back as ``v``)."""
    v = float(v)
    if not math.isfinite(v):
        raise ScenarioError(f"cannot export a non-finite controller constant ({v!r})")
    s = repr(v)
    if "." not in s and "e" not in s:
        s += ".0"
    return s


def _arr(a) -> str:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        return "{" + ", ".join(_c(x) for x in a) + "}"
    return "{" + ", ".join(_arr(x) for x in a) + "}"


def parameters(cp) -> dict:
    """The module's constants from a compile: name -> value (float, int or nested lists).

    Parameters
    ----------
    cp : qmadrc.sim.engine.Compiled
        The scenario's compile.

    Returns
    -------
    dict
        ``Tc`` (s); ``kind`` (its code); the four observers' ``Phi``, ``Gam`` (4, 3, 3); per channel
        ``kp``, ``kd``, ``ki``, ``iaw`` (1 / anti_windup_time), ``u_open``; the roll, pitch, yaw
        gains ``b`` and ``ib`` = 1 / b; altitude's ``bscale_z``, ``use_g``, ``ge_hskid``,
        ``ge_zstar2``, ``inv_m``; ``grav``; the mixer's ``kf``, ``km``, ``omega_max``, ``inv_kf``,
        ``inv_km`` (the vehicle's, as the simulation mixes); the mission's ``mission``,
        ``mis_every``, ``mis_eso``, ``mis_kp``, ``mis_kd``, ``mis_tilt``, ``mis_phi``, ``mis_gam``.
    """
    C, P, Pn = cp.C, cp.P, cp.Pn
    kind = int(C[base.C_KIND])
    k = base.C_K
    b = [C[base.C_BSCALE + ch] * Pn[L.A1 + 5 + ch] for ch in range(3)]  # engine.bhat, channels 0-2
    zeros = [0.0] * 4
    mission = C[base.C_MIS_ON] != 0.0
    return {
        "Tc": float(cp.Tc), "kind": kind,
        "Phi": np.asarray(cp.Phi, dtype=float), "Gam": np.asarray(cp.Gam, dtype=float),
        "kp": [C[base.K_KP + ch] for ch in range(4)] if kind != _off.CODE else zeros,
        "kd": [C[base.K_KD + ch] for ch in range(4)] if kind != _off.CODE else zeros,
        "ki": [C[_pid.K_KI + ch] for ch in range(4)] if kind == _pid.CODE else zeros,
        "iaw": [C[_pid.K_IAW + ch] for ch in range(4)] if kind == _pid.CODE else zeros,
        "u_open": [C[_off.K_U + i] for i in range(4)] if kind == _off.CODE else zeros,
        "b": b, "ib": [1.0 / x for x in b],
        "bscale_z": C[base.C_BSCALE + 3],
        "use_g": int(C[base.C_USE_G] != 0.0 and Pn[L.GE_ON] != 0.0),
        "ge_hskid": Pn[L.GE_HSKID], "ge_zstar2": Pn[L.GE_ZSTAR2], "inv_m": Pn[L.INV_M], "grav": Pn[L.GRAV],
        "kf": P[L.KF], "km": P[L.KM], "omega_max": P[L.OMEGA_MAX], "inv_kf": P[L.INV_KF], "inv_km": P[L.INV_KM],
        "mission": int(mission), "mis_every": int(C[base.C_MIS_EVERY]) if mission else 1,
        "mis_eso": int(C[base.C_MIS_ESO] != 0.0), "mis_kp": C[base.C_MIS_KP], "mis_kd": C[base.C_MIS_KD],
        "mis_tilt": C[base.C_MIS_TILT],
        "mis_phi": np.asarray(C[base.C_MIS_PHI:base.C_MIS_PHI + 9], dtype=float).reshape(3, 3),
        "mis_gam": np.asarray(C[base.C_MIS_GAM:base.C_MIS_GAM + 9], dtype=float).reshape(3, 3),
    }


_KIND_NAMES = {0: "OFF", 1: "PD", 2: "ADRC", 3: "PID"}

HEADER = r"""/* qmadrc_controller.h: the controller of scenario '@NAME@', exported by qmadrc @VERSION@
 * (qmadrc export-c). Dependency-free C99: no dynamic memory, no globals but the constant
 * parameters in qmadrc_controller.c. docs/export.md of qmadrc is the integration note.
 *
 * Build: cc -std=c99 -O2 -c qmadrc_controller.c            (double)
 *        cc -std=c99 -O2 -DQMADRC_FLOAT=1 -c qmadrc_controller.c  (float)
 * Link with -lm. Bit-for-bit agreement with the simulation needs IEEE double arithmetic without
 * fused multiply-add contraction (gcc -std=c99 does not contract; with clang or -std=gnu99 add
 * -ffp-contract=off).
 *
 * Controller kind: @KIND@.  Mission position loop: @MISSION@.
 */
#ifndef QMADRC_CONTROLLER_H
#define QMADRC_CONTROLLER_H

#ifndef QMADRC_FLOAT
#define QMADRC_FLOAT 0
#endif
#if QMADRC_FLOAT
typedef float qmadrc_real;
#else
typedef double qmadrc_real;
#endif

#define QMADRC_KIND_OFF 0
#define QMADRC_KIND_PD 1
#define QMADRC_KIND_ADRC 2
#define QMADRC_KIND_PID 3
#define QMADRC_KIND @KINDCODE@          /* the exported controller.kind */
#define QMADRC_MISSION @MISSIONFLAG@       /* 1: qmadrc_step runs the mission's position loop */
#define QMADRC_MIS_EVERY @MISEVERY@     /* the position loop runs at periods k with k % QMADRC_MIS_EVERY == 0 */
#define QMADRC_TC @TC@  /* the control period the module was discretised at, s: call qmadrc_step every QMADRC_TC */
#define QMADRC_RATE_HZ @RATE@

/* Return codes of qmadrc_step. */
#define QMADRC_OK 0
#define QMADRC_NONFINITE 1  /* a command is not finite: out->U_cmd holds it, the rest is untouched */

/* The controller's state, owned by the caller; set by qmadrc_init, advanced by qmadrc_step. */
typedef struct {
    qmadrc_real xh[4][3];   /* per channel (roll, pitch, yaw, altitude): the observer's estimates of the
                               output (rad, m), its rate (rad/s, m/s) and the total disturbance (rad/s^2, m/s^2) */
    qmadrc_real integ[4];   /* pid: the integral per channel (rad/s^2, m/s^2); 0 for the other kinds */
    qmadrc_real xp[2][3];   /* mission with an observer: x and y position (m), velocity (m/s), disturbance (m/s^2) */
    qmadrc_real att[2];     /* mission: the roll and pitch set-points of the last position-loop period (rad) */
    unsigned int phase;     /* the period counter modulo QMADRC_MIS_EVERY (0: the position loop runs) */
} qmadrc_state;

/* What one period gives. */
typedef struct {
    qmadrc_real U_cmd[4];   /* commanded U1 (N), U2 (N), U3 (N), U4 (N m) */
    qmadrc_real U[4];       /* U1..U4 the clipped rotor speeds give (what the observers are fed) */
    qmadrc_real omega[4];   /* rotor speeds through the mixer, rad/s, clipped to [0, omega_max] */
    qmadrc_real omega_r;    /* -omega1 + omega2 - omega3 + omega4, rad/s */
    qmadrc_real ref[4];     /* the references the attitude loop flew (mission: roll and pitch from the position loop) */
} qmadrc_output;

/* Reset the state: the observers' outputs start at the first measurement y0 (12, the order of
 * qmadrc_step's ym), their rates and disturbances at 0, the integrals at 0, the period counter at 0. */
void qmadrc_init(qmadrc_state *s, const qmadrc_real y0[12]);

/* One control period, to be called every QMADRC_TC seconds.
 *   ym      the 12 measured quantities in state order phi, dphi, theta, dtheta, psi, dpsi, z, dz,
 *           x, dx, y, dy (rad, rad/s, m, m/s; world-frame position and velocity, z up, Euler
 *           angles roll-pitch-yaw): what the sensors give this period;
 *   r, dr   the four channel references (roll, pitch, yaw rad; altitude m) and their slopes
 *           (rad/s, m/s), channel order roll, pitch, yaw, altitude; with a mission roll's and
 *           pitch's are ignored (the position loop sets them);
 *   pos_ref with a mission: x_ref (m), vx_ref (m/s), y_ref (m), vy_ref (m/s); NULL otherwise;
 *   out     written: the commands, the rotor speeds and the U they give.
 * Returns QMADRC_OK, or QMADRC_NONFINITE (the state is then not to be trusted: re-initialise). */
int qmadrc_step(qmadrc_state *s, const qmadrc_real ym[12], const qmadrc_real r[4], const qmadrc_real dr[4],
                const qmadrc_real pos_ref[4], qmadrc_output *out);

#endif /* QMADRC_CONTROLLER_H */
"""

SOURCE = r"""/* qmadrc_controller.c: the controller of scenario '@NAME@', exported by qmadrc @VERSION@.
 * Each operation is the simulation's (qmadrc.sim.engine's closed loop), in the same order:
 * change nothing here without re-running the export's round trip. */
#include "qmadrc_controller.h"

#include <math.h>
#include <stddef.h>

#if QMADRC_FLOAT
#define QM_COS cosf
#define QM_SIN sinf
#define QM_TAN tanf
#define QM_SQRT sqrtf
#define QM_ASIN asinf
#define QM_ATAN2 atan2f
#else
#define QM_COS cos
#define QM_SIN sin
#define QM_TAN tan
#define QM_SQRT sqrt
#define QM_ASIN asin
#define QM_ATAN2 atan2
#endif
#define R(x) ((qmadrc_real)(x))

/* Input index (U1..U4 = 0..3) and measurement index of each channel (roll, pitch, yaw, altitude). */
static const int INPUT[4] = {@INPUT@};
static const int STATE[4] = {@STATE@};

struct qmadrc_params {
    qmadrc_real Phi[4][3][3], Gam[4][3][3];  /* the channels' discrete observers (qmadrc.control.adrc.discretise) */
    qmadrc_real kp[4], kd[4], ki[4], iaw[4]; /* gains per channel; iaw = 1 / anti_windup_time (pid) */
    qmadrc_real u_open[4];                   /* off: U1..U4 held */
    qmadrc_real b[3], ib[3];                 /* roll, pitch, yaw input gains of the model and their reciprocals */
    qmadrc_real bscale_z, ge_hskid, ge_zstar2, inv_m, grav;  /* altitude's gain: bscale G(z) cos cos / m */
    int use_g;                               /* 1: G(z) of the ground effect in altitude's gain */
    qmadrc_real kf, km, omega_max, inv_kf, inv_km;  /* the mixer (Eq. 13) */
    int mis_eso;                             /* mission: 1 an observer per axis, 0 PD on the measurements */
    qmadrc_real mis_kp, mis_kd, mis_tilt;    /* position loop: 1/s^2, 1/s, rad */
    qmadrc_real mis_phi[3][3], mis_gam[3][3];  /* its x/y observer, discretised at QMADRC_MIS_EVERY * QMADRC_TC */
};

/* The parameters (the module's only global). */
static const struct qmadrc_params QP = {
@PARAMS@
};

static qmadrc_real qm_max(qmadrc_real a, qmadrc_real b) { return a > b ? a : b; }
static qmadrc_real qm_min(qmadrc_real a, qmadrc_real b) { return a < b ? a : b; }

/* xh += Lc (y - xh[0]), Lc = Gam[:, 2] (qmadrc.control.adrc.eso_correct). */
static void eso_correct(qmadrc_real xh[3], const qmadrc_real G[3][3], qmadrc_real y)
{
    qmadrc_real e = y - xh[0];
    int i;
    for (i = 0; i < 3; i++)
        xh[i] += G[i][2] * e;
}

/* xh <- Phi xh + Gam[:, 0] v + Gam[:, 1] y (qmadrc.control.adrc.eso_predict). */
static void eso_predict(qmadrc_real xh[3], const qmadrc_real F[3][3], const qmadrc_real G[3][3],
                        qmadrc_real v, qmadrc_real y)
{
    qmadrc_real a = xh[0], b = xh[1], c = xh[2];
    int i;
    for (i = 0; i < 3; i++)
        xh[i] = F[i][0] * a + F[i][1] * b + F[i][2] * c + G[i][0] * v + G[i][1] * y;
}

/* Rotor speeds for commanded U, clipped to [0, omega_max], the U they give; returns Omega_r
 * (qmadrc.model.plant.mix and forward). */
static qmadrc_real mix(const qmadrc_real U[4], qmadrc_real omega[4], qmadrc_real Ua[4])
{
    qmadrc_real wmax2 = QP.omega_max * QP.omega_max;
    qmadrc_real s13 = R(0.5) * (U[0] * QP.inv_kf + U[3] * QP.inv_km);
    qmadrc_real s24 = R(0.5) * (U[0] * QP.inv_kf - U[3] * QP.inv_km);
    qmadrc_real w1 = R(0.5) * (s13 + U[2] * QP.inv_kf);
    qmadrc_real w3 = R(0.5) * (s13 - U[2] * QP.inv_kf);
    qmadrc_real w4 = R(0.5) * (s24 + U[1] * QP.inv_kf);
    qmadrc_real w2 = R(0.5) * (s24 - U[1] * QP.inv_kf);
    w1 = qm_min(qm_max(w1, R(0.0)), wmax2);
    w2 = qm_min(qm_max(w2, R(0.0)), wmax2);
    w3 = qm_min(qm_max(w3, R(0.0)), wmax2);
    w4 = qm_min(qm_max(w4, R(0.0)), wmax2);
    omega[0] = QM_SQRT(w1);
    omega[1] = QM_SQRT(w2);
    omega[2] = QM_SQRT(w3);
    omega[3] = QM_SQRT(w4);
    Ua[0] = QP.kf * (w1 + w2 + w3 + w4);
    Ua[1] = QP.kf * (w4 - w2);
    Ua[2] = QP.kf * (w1 - w3);
    Ua[3] = QP.km * (w1 - w2 + w3 - w4);
    return -omega[0] + omega[1] - omega[2] + omega[3];
}

#if QMADRC_MISSION
/* The position loop: roll and pitch set-points from the x/y errors (qmadrc.control.position.command). */
static void position(qmadrc_state *s, const qmadrc_real ym[12], const qmadrc_real p[4], qmadrc_real psi)
{
    qmadrc_real kp = QP.mis_kp, kd = QP.mis_kd, ax, ay, gg, amax, a, c, sn, fwd, left, n;
    if (QP.mis_eso) {
        eso_correct(s->xp[0], QP.mis_gam, ym[8]);
        eso_correct(s->xp[1], QP.mis_gam, ym[10]);
        ax = kp * (p[0] - s->xp[0][0]) + kd * (p[1] - s->xp[0][1]) - s->xp[0][2];
        ay = kp * (p[2] - s->xp[1][0]) + kd * (p[3] - s->xp[1][1]) - s->xp[1][2];
    } else {
        ax = kp * (p[0] - ym[8]) + kd * (p[1] - ym[9]);
        ay = kp * (p[2] - ym[10]) + kd * (p[3] - ym[11]);
    }
    gg = qm_max(QP.grav, R(1e-9));
    amax = gg * QM_TAN(QP.mis_tilt);
    a = QM_SQRT(ax * ax + ay * ay);
    if (a > amax) {
        ax *= amax / a;
        ay *= amax / a;
    }
    c = QM_COS(psi);
    sn = QM_SIN(psi);
    fwd = ax * c + ay * sn;
    left = -ax * sn + ay * c;
    n = QM_SQRT(ax * ax + ay * ay + gg * gg);
    s->att[0] = QM_ASIN(-left / n);
    s->att[1] = QM_ATAN2(fwd, gg);
    if (QP.mis_eso) {
        eso_predict(s->xp[0], QP.mis_phi, QP.mis_gam, ax, ym[8]);
        eso_predict(s->xp[1], QP.mis_phi, QP.mis_gam, ay, ym[10]);
    }
}
#endif

void qmadrc_init(qmadrc_state *s, const qmadrc_real y0[12])
{
    int ch, i;
    for (ch = 0; ch < 4; ch++) {
        s->xh[ch][0] = y0[STATE[ch]];
        s->xh[ch][1] = R(0.0);
        s->xh[ch][2] = R(0.0);
        s->integ[ch] = R(0.0);
    }
    for (i = 0; i < 3; i++) {
        s->xp[0][i] = R(0.0);
        s->xp[1][i] = R(0.0);
    }
    s->xp[0][0] = y0[8];
    s->xp[1][0] = y0[10];
    s->att[0] = R(0.0);
    s->att[1] = R(0.0);
    s->phase = 0u;
}

int qmadrc_step(qmadrc_state *s, const qmadrc_real ym[12], const qmadrc_real r_in[4], const qmadrc_real dr_in[4],
                const qmadrc_real pos_ref[4], qmadrc_output *out)
{
    qmadrc_real y[4], b[4], ib[4], r[4], dr[4], G;
    int ch;
    for (ch = 0; ch < 4; ch++) {
        y[ch] = ym[STATE[ch]];
        r[ch] = r_in[ch];
        dr[ch] = dr_in[ch];
    }
    for (ch = 0; ch < 3; ch++) {
        b[ch] = QP.b[ch];
        ib[ch] = QP.ib[ch];
    }
    /* Altitude's gain follows the ground effect G(z) and the tilt (engine.bhat). */
    G = R(1.0);
    if (QP.use_g) {
        qmadrc_real zr = (y[3] > R(0.0) ? y[3] : R(0.0)) + QP.ge_hskid;
        qmadrc_real zr2 = zr * zr;
        G = zr2 / (zr2 - QP.ge_zstar2);
    }
    b[3] = QP.bscale_z * G * QM_COS(y[0]) * QM_COS(y[1]) * QP.inv_m;
    ib[3] = R(1.0) / b[3];
#if QMADRC_MISSION
    if (pos_ref != NULL && s->phase == 0u)
        position(s, ym, pos_ref, y[2]);
    r[0] = s->att[0];
    r[1] = s->att[1];
    dr[0] = R(0.0);
    dr[1] = R(0.0);
#else
    (void)pos_ref;
#endif
    for (ch = 0; ch < 4; ch++)
        eso_correct(s->xh[ch], QP.Gam[ch], y[ch]);
    for (ch = 0; ch < 4; ch++) {
        qmadrc_real u0;
        switch (QMADRC_KIND) {
        case QMADRC_KIND_ADRC:
            out->U_cmd[INPUT[ch]] = (QP.kp[ch] * (r[ch] - s->xh[ch][0]) + QP.kd[ch] * (dr[ch] - s->xh[ch][1])
                                     - s->xh[ch][2]) * ib[ch];
            break;
        case QMADRC_KIND_PD:
        case QMADRC_KIND_PID:
            /* Rates as measured (gyros, vertical speed); gravity fed forward on altitude. */
            u0 = QP.kp[ch] * (r[ch] - ym[STATE[ch]]) + QP.kd[ch] * (dr[ch] - ym[STATE[ch] + 1]);
            if (QMADRC_KIND == QMADRC_KIND_PID)
                u0 = u0 + s->integ[ch];
            if (ch == 3)
                u0 += QP.grav;
            out->U_cmd[INPUT[ch]] = u0 * ib[ch];
            break;
        default:
            out->U_cmd[ch] = QP.u_open[ch];
            break;
        }
    }
    for (ch = 0; ch < 4; ch++) {
        out->ref[ch] = r[ch];
        if (!isfinite(out->U_cmd[ch]))
            return QMADRC_NONFINITE;
    }
    out->omega_r = mix(out->U_cmd, out->omega, out->U);
    if (QMADRC_KIND == QMADRC_KIND_PID) {
        /* Back-calculation anti-windup: the integral bleeds off while the rotors saturate. */
        for (ch = 0; ch < 4; ch++) {
            int j = INPUT[ch];
            s->integ[ch] += R(QMADRC_TC) * (QP.ki[ch] * (r[ch] - ym[STATE[ch]])
                                           + QP.iaw[ch] * b[ch] * (out->U[j] - out->U_cmd[j]));
        }
    }
    for (ch = 0; ch < 4; ch++)
        eso_predict(s->xh[ch], QP.Phi[ch], QP.Gam[ch], b[ch] * out->U[INPUT[ch]], y[ch]);
#if QMADRC_MISSION
    s->phase = (s->phase + 1u) % (unsigned int)QMADRC_MIS_EVERY;
#endif
    return QMADRC_OK;
}
"""

REPLAY = r"""/* replay.c: run the exported controller over a qmadrc log and print its commands.
 *
 *   cc -std=c99 -O2 -o replay replay.c qmadrc_controller.c -lm
 *   ./replay RUN/timeseries.csv > commands.csv
 *
 * Reads the log's header and, per row (every control period: [simulation] log_every = 1), the
 * columns the controller reads: the measurements <name>_meas (phi_meas .. dy_meas), the references
 * phi_ref, theta_ref, psi_ref, z_ref and their slopes dphi_ref .. dz_ref, and for a mission x_ref,
 * y_ref, vx_ref, vy_ref. The slopes and the measurements are logged with [sensors] log = true; a log
 * without them is replayed with the true state for the measurements and slopes of 0 (exact for a run
 * without sensor noise, bias, sampling, delay or faults, and with step references such as the
 * paper's), said on stderr. The controller starts from the first row's true state (phi .. dy), as
 * the simulation's does. Writes "t,U1_cmd,U2_cmd,U3_cmd,U4_cmd" and one row per period to stdout
 * (%.17g: the double build's values exactly). Exit 0 done, 1 a bad log, 2 bad arguments, 3 a
 * non-finite command. */
#include "qmadrc_controller.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAXLINE 262144
#define MAXCOL 2048

static const char *const STATES[12] = {"phi", "dphi", "theta", "dtheta", "psi", "dpsi",
                                       "z", "dz", "x", "dx", "y", "dy"};
static const char *const SYMBOLS[4] = {"phi", "theta", "psi", "z"};

static int find(char *const *names, int n, const char *name)
{
    int i;
    for (i = 0; i < n; i++)
        if (strcmp(names[i], name) == 0)
            return i;
    return -1;
}

static void chomp(char *s)
{
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == '\n' || s[n - 1] == '\r'))
        s[--n] = '\0';
}

int main(int argc, char **argv)
{
    static char header[MAXLINE], line[MAXLINE];
    static char *names[MAXCOL];
    static double v[MAXCOL];
    int ncol = 0, i, ch, c_t, c_meas[12], c_state[12], c_ref[4], c_dr[4], c_pos[4];
    long row = 0;
    char name[64], *p;
    FILE *f;
    qmadrc_state st;
    qmadrc_output out;
    qmadrc_real ym[12], y0[12], r[4], dr[4], pos[4];

    if (argc != 2) {
        fprintf(stderr, "usage: %s RUN/timeseries.csv\n", argv[0]);
        return 2;
    }
    f = fopen(argv[1], "r");
    if (f == NULL) {
        fprintf(stderr, "replay: cannot open %s\n", argv[1]);
        return 2;
    }
    if (fgets(header, sizeof header, f) == NULL) {
        fprintf(stderr, "replay: %s is empty\n", argv[1]);
        return 1;
    }
    chomp(header);
    for (p = strtok(header, ","); p != NULL; p = strtok(NULL, ",")) {
        if (ncol == MAXCOL) {
            fprintf(stderr, "replay: more than %d columns\n", MAXCOL);
            return 1;
        }
        names[ncol++] = p;
    }
    c_t = find(names, ncol, "t");
    if (c_t < 0) {
        fprintf(stderr, "replay: no column t: not a qmadrc timeseries.csv\n");
        return 1;
    }
    for (i = 0; i < 12; i++) {
        sprintf(name, "%s_meas", STATES[i]);
        c_state[i] = find(names, ncol, STATES[i]);
        c_meas[i] = find(names, ncol, name);
        if (c_meas[i] < 0) {
            if (i == 0)
                fprintf(stderr, "replay: no <name>_meas columns ([sensors] log = true logs them): the true "
                                "state is taken as measured (exact only without a sensor model)\n");
            c_meas[i] = c_state[i];
        }
        if (c_meas[i] < 0) {
            fprintf(stderr, "replay: neither %s nor %s in the log\n", name, STATES[i]);
            return 1;
        }
        if (c_state[i] < 0)
            c_state[i] = c_meas[i];
    }
    for (ch = 0; ch < 4; ch++) {
        sprintf(name, "%s_ref", SYMBOLS[ch]);
        c_ref[ch] = find(names, ncol, name);
        if (c_ref[ch] < 0) {
            fprintf(stderr, "replay: no column %s in the log\n", name);
            return 1;
        }
        sprintf(name, "d%s_ref", SYMBOLS[ch]);
        c_dr[ch] = find(names, ncol, name);
        if (c_dr[ch] < 0 && ch == 0)
            fprintf(stderr, "replay: no reference slopes (d<symbol>_ref; [sensors] log = true logs them): "
                            "taken as 0 (exact for step references)\n");
    }
    c_pos[0] = find(names, ncol, "x_ref");
    c_pos[1] = find(names, ncol, "vx_ref");
    c_pos[2] = find(names, ncol, "y_ref");
    c_pos[3] = find(names, ncol, "vy_ref");
    if (QMADRC_MISSION && (c_pos[0] < 0 || c_pos[2] < 0)) {
        fprintf(stderr, "replay: the module flies a mission but the log has no x_ref, y_ref\n");
        return 1;
    }
    if (QMADRC_MISSION && (c_pos[1] < 0 || c_pos[3] < 0))
        fprintf(stderr, "replay: no vx_ref, vy_ref ([sensors] log = true logs them): taken as 0\n");

    printf("t,U1_cmd,U2_cmd,U3_cmd,U4_cmd\n");
    while (fgets(line, sizeof line, f) != NULL) {
        int n = 0;
        double tk;
        chomp(line);
        if (line[0] == '\0')
            continue;
        for (p = strtok(line, ","); p != NULL && n < MAXCOL; p = strtok(NULL, ","))
            v[n++] = strtod(p, NULL);
        if (n != ncol) {
            fprintf(stderr, "replay: row %ld has %d fields, the header %d\n", row + 1, n, ncol);
            return 1;
        }
        tk = (double)row * QMADRC_TC;
        if (fabs(v[c_t] - tk) > 1e-6 * QMADRC_TC) {
            fprintf(stderr, "replay: row %ld is at t = %.17g s, not %.17g s: the log must hold every control "
                            "period ([simulation] log_every = 1) at the module's rate, %g Hz\n",
                    row + 1, v[c_t], tk, QMADRC_RATE_HZ);
            return 1;
        }
        for (i = 0; i < 12; i++)
            ym[i] = (qmadrc_real)v[c_meas[i]];
        if (row == 0) {
            for (i = 0; i < 12; i++)
                y0[i] = (qmadrc_real)v[c_state[i]];
            qmadrc_init(&st, y0);
        }
        for (ch = 0; ch < 4; ch++) {
            r[ch] = (qmadrc_real)v[c_ref[ch]];
            dr[ch] = c_dr[ch] < 0 ? (qmadrc_real)0 : (qmadrc_real)v[c_dr[ch]];
        }
        for (i = 0; i < 4; i++)
            pos[i] = c_pos[i] < 0 ? (qmadrc_real)0 : (qmadrc_real)v[c_pos[i]];
        if (qmadrc_step(&st, ym, r, dr, QMADRC_MISSION ? pos : NULL, &out) != QMADRC_OK) {
            fprintf(stderr, "replay: a non-finite command at t = %.17g s\n", v[c_t]);
            return 3;
        }
        printf("%.17g,%.17g,%.17g,%.17g,%.17g\n", v[c_t], (double)out.U_cmd[0], (double)out.U_cmd[1],
               (double)out.U_cmd[2], (double)out.U_cmd[3]);
        row++;
    }
    fclose(f);
    return 0;
}
"""


def _params_block(prm: dict) -> str:
    """The initialiser of ``struct qmadrc_params`` (qmadrc_controller.c), field by field."""
    c, a = _c, _arr
    rows = [
        f"    {a(prm['Phi'])},", f"    {a(prm['Gam'])},",
        f"    {a(prm['kp'])}, {a(prm['kd'])}, {a(prm['ki'])}, {a(prm['iaw'])},",
        f"    {a(prm['u_open'])},",
        f"    {a(prm['b'])}, {a(prm['ib'])},",
        f"    {c(prm['bscale_z'])}, {c(prm['ge_hskid'])}, {c(prm['ge_zstar2'])}, {c(prm['inv_m'])}, {c(prm['grav'])},",
        f"    {int(prm['use_g'])},",
        f"    {c(prm['kf'])}, {c(prm['km'])}, {c(prm['omega_max'])}, {c(prm['inv_kf'])}, {c(prm['inv_km'])},",
        f"    {int(prm['mis_eso'])},",
        f"    {c(prm['mis_kp'])}, {c(prm['mis_kd'])}, {c(prm['mis_tilt'])},",
        f"    {a(prm['mis_phi'])}, {a(prm['mis_gam'])}",
    ]
    return "\n".join(rows)


def sources(scenario, cp=None) -> dict[str, str]:
    """The module's three files as text: {file name: its C source}.

    Parameters
    ----------
    scenario : qmadrc.config.scenario.Scenario
        The scenario whose controller is exported.
    cp : qmadrc.sim.engine.Compiled, optional
        Its compile (made here if not given).

    Returns
    -------
    dict of str to str
        ``qmadrc_controller.h``, ``qmadrc_controller.c``, ``replay.c``.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If the scenario holds what the module cannot carry (:func:`refusals`), naming it.
    """
    from .. import __version__

    cp = scenario.compile(log_every=0) if cp is None else cp
    why = refusals(scenario, cp)
    if why:
        raise ScenarioError("cannot export the controller as C: " + "; ".join(why))
    prm = parameters(cp)
    subs = {
        "@NAME@": str(scenario.name).replace("*/", "* /"), "@VERSION@": __version__,
        "@KIND@": scenario.controller.kind, "@KINDCODE@": str(prm["kind"]),
        "@MISSION@": (f"on, every {prm['mis_every']} control period(s), "
                      + ("an observer per axis" if prm["mis_eso"] else "PD on the measured position"))
        if prm["mission"] else "none",
        "@MISSIONFLAG@": str(prm["mission"]), "@MISEVERY@": str(prm["mis_every"]),
        "@TC@": _c(prm["Tc"]), "@RATE@": _c(1.0 / prm["Tc"]),
        "@INPUT@": ", ".join(map(str, INPUT)), "@STATE@": ", ".join(map(str, STATE)),
        "@PARAMS@": _params_block(prm),
    }

    def fill(text):
        for k, v in subs.items():
            text = text.replace(k, v)
        return text

    return {"qmadrc_controller.h": fill(HEADER), "qmadrc_controller.c": fill(SOURCE), "replay.c": REPLAY}


def export(scenario, folder, cp=None) -> list[Path]:
    """Write the module's files (:data:`FILES`) into ``folder`` (which must exist).

    Parameters
    ----------
    scenario : qmadrc.config.scenario.Scenario
        The scenario whose controller is exported.
    folder : path-like
        Where the files go.
    cp : qmadrc.sim.engine.Compiled, optional
        The scenario's compile.

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If the scenario holds what the module cannot carry, naming it (nothing written).
    """
    texts = sources(scenario, cp)
    out = []
    for name, text in texts.items():
        p = Path(folder) / name
        p.write_text(text)
        out.append(p)
    return out
