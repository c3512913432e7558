"""Index layout of the flat float64 plant-parameter vector ``P`` used by the compiled kernels.

One vector ``P`` per simulated vehicle. :func:`qmadrc.plant.pack` writes the *primary*
parameters (what a scenario states: mass, inertias, lengths, coefficients, switches) and
:func:`qmadrc.plant.derive` computes every *derived* term from them (a1..a8 of Eq. 11,
reciprocals, the ground-effect pole, the wind's sin/cos split). A kernel that changes a
primary parameter during a run (a moving arm, a payload) calls the compiled
``derive_inertial`` again, the same code ``derive`` runs when packing. Kernels read ``P`` by
this module's integer constants (numba freezes them at compile time). Disturbances that are
switched off are packed as zeros (drag, wind) or by a flag (ground effect, CoM coupling, ground
contact).

Each slot is declared once, in :data:`PLANT` (name, size, unit, kind, doc); its index constant
(``M``, ``DRAG``, ...) and ``SIZE`` follow from the order of the declaration, so adding a slot is
one line, with no renumbering. :func:`table` prints the layout.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

NGUST = 8  # gusts a scenario may have
NLINK = 4  # links an arm's chain may have (qmadrc.multibody)
TURB_AXIS = 12  # turbulence filter numbers per axis: Phi (2x2), chol(Qd) (3), c (2), chol(Pinf) (3)


class Slot(NamedTuple):
    """One quantity of a packed vector: ``size`` consecutive floats from its index.

    Parameters
    ----------
    name : str
        The slot's name; its index constant in the module that lays the vector out.
    size : int, default 1
        Consecutive floats it takes.
    unit : str, default "-"
        The SI unit of its values ("-" for none).
    kind : str, default "primary"
        "primary" (packed from the scenario), "derived" (computed by ``plant.derive``) or
        "state" (written by a kernel during the run).
    doc : str, default ""
        What it is, for :func:`table`.
    type : str, default "real"
        "real", "switch" (0 or 1) or "count" (a whole number, exact below 2^53); checked by
        :func:`check_types`.
    source : str, default ""
        Where packing reads the slot: a dotted path from the packing's roots ("vehicle.mass",
        "disturbances.ground_effect.rho"), written by :func:`pack_sources`; "" for a slot its
        feature's own code writes.
    """

    name: str
    size: int = 1
    unit: str = "-"
    kind: str = "primary"  # "primary" (packed from the scenario), "derived" (plant.derive), "state" (a kernel's)
    doc: str = ""
    type: str = "real"  # "real", "switch" (0 or 1) or "count" (a whole number, exact below 2^53)
    source: str = ""  # where packing reads it: a dotted path from the packing's roots ("vehicle.mass")


PLANT: tuple[Slot, ...] = (
    # --- primary parameters: the vehicle and the paper's disturbances ---
    Slot("M", unit="kg", doc="mass", source="vehicle.mass"),
    Slot("GRAV", unit="m/s^2", doc="gravity", source="vehicle.g"),
    Slot("IXX", unit="kg m^2", doc="roll inertia", source="vehicle.Ixx"),
    Slot("IYY", unit="kg m^2", doc="pitch inertia", source="vehicle.Iyy"),
    Slot("IZZ", unit="kg m^2", doc="yaw inertia", source="vehicle.Izz"),
    Slot("ARM_L", unit="m", doc="l of Eq. 11 (multiplies U2, U3)", source="vehicle.arm_length"),
    Slot("JR", unit="kg m^2", doc="rotor inertia", source="vehicle.Jr"),
    Slot("ZG_TRUE", unit="m", doc="the vehicle's CoM shift along z", source="vehicle.z_G"),
    Slot("COM_ON", type="switch", doc="switch: Eq. 6 CoM coupling", source="disturbances.com_coupling"),
    Slot("KF", unit="N s^2", doc="thrust coefficient", source="vehicle.kf"),
    Slot("KM", unit="N m s^2", doc="drag-torque coefficient", source="vehicle.km"),
    Slot("OMEGA_MAX", unit="rad/s", doc="rotor speed limit", source="vehicle.omega_max"),
    Slot("ROTOR_R", unit="m", doc="rotor radius", source="vehicle.rotor_radius"),
    Slot("DRAG", 6, unit="1/s", doc="drag coefficients per velocity state (dphi dtheta dpsi dz dx dy)", source="disturbances.drag.effective"),
    Slot("GE_ON", type="switch", doc="switch: ground effect", source="disturbances.ground_effect.enabled"),
    Slot("GE_RHO", doc="ground-effect coefficient rho", source="disturbances.ground_effect.rho"),
    Slot("GE_HSKID", unit="m", doc="rotor height above the ground when the skids touch it", source="disturbances.ground_effect.skid_height"),
    Slot("WIND_N", unit="rad/s", doc="angular frequency n of Eq. 4"),
    Slot("WIND_ALPHA", 6, doc="wind alpha_i of Eq. 4, per velocity state"),
    Slot("WIND_BETA", 6, doc="wind beta_i of Eq. 4, per velocity state"),
    Slot("WIND_PHASE", 6, unit="rad", doc="wind phase_i, per velocity state"),
    Slot("CONTACT_ON", type="switch", doc="switch: ground contact", source="disturbances.ground_contact"),
    # The moving arm and payloads (qmadrc.arm): a switch, the values the arm's changes are applied
    # to, the arm's constants, and the program's sizes; the program itself (knot times, extensions,
    # then mass, grasp and release time per payload) follows the fixed layout, from index SIZE.
    Slot("ARM_ON", type="switch", doc="switch: the moving arm and payloads"),
    Slot("ARM_M0", unit="kg", doc="mass with the arm at ARM_DREF and no payload"),
    Slot("ARM_ZG0", unit="m", doc="CoM shift with the arm at ARM_DREF and no payload"),
    Slot("ARM_I0", 3, unit="kg m^2", doc="Ixx, Iyy, Izz with the arm at ARM_DREF and no payload"),
    Slot("ARM_MR", unit="kg", doc="the arm's (moving) mass"),
    Slot("ARM_DREF", unit="m", doc="the extension at which ARM_M0.. hold"),
    Slot("ARM_DREF2", unit="m^2", doc="the squared distance the parallel-axis term is taken from"),
    Slot("ARM_TIP", unit="m", doc="payload below the arm's CoM (L_r / 2)"),
    Slot("ARM_DR2", unit="m^2", doc="D_r^2"),
    Slot("ARM_KPA", type="switch", doc="1: textbook parallel-axis term m_r d1^2 in Ixx, Iyy; 0: Eq. 8 as printed"),
    Slot("ARM_REACT", type="switch", doc="switch: the arm's reaction on the body (momentum)"),
    Slot("ARM_JDOT", type="switch", doc="switch: the rate-of-inertia term (d/dt J) omega"),
    Slot("ARM_FF", type="switch", doc="switch: the controller's model follows the changes (feed-forward)"),
    Slot("ARM_SHAPE", type="count", doc="0 piecewise linear, 1 minimum jerk between knots"),
    Slot("ARM_NK", type="count", doc="knots in the extension profile"),
    Slot("ARM_NPL", type="count", doc="payloads"),
    # Faults (qmadrc.faults): rotor i delivers ROTOR_EFF[i] of its thrust and drag torque from
    # ROTOR_T0[i] to ROTOR_T1[i] (healthy outside; FAULT_ON says whether any rotor has a fault).
    Slot("ROTOR_EFF", 4, doc="rotor efficiency, per rotor"),
    Slot("ROTOR_T0", 4, unit="s", doc="fault start, per rotor"),
    Slot("ROTOR_T1", 4, unit="s", doc="fault end, per rotor"),
    Slot("FAULT_ON", type="switch", doc="switch: any rotor fault"),
    # Wind additions (qmadrc.wind): gusts and Dryden turbulence, a wind velocity that acts through
    # the translational drag of Eq. 1.
    Slot("GUST_N", type="count", doc="gusts in use"),
    Slot("GUST", 4 * NGUST, doc="per gust: axis + 3 x shape, amplitude (m/s), start (s), duration (s)"),
    Slot("TURB_ON", type="switch", doc="switch: Dryden turbulence"),
    Slot("TURB_SEED", type="count", doc="the turbulence stream's seed (an integer below 2^53, stored exactly)"),
    Slot("TURB", 3 * TURB_AXIS, doc="per axis x, y, z: Phi (2x2), chol(Qd) (l11, l21, l22), c (2), chol(Pinf) (3)"),
    # --- derived by plant.derive (never written by Python) ---
    Slot("ZG", unit="m", kind="derived", doc="CoM shift used by the Eq. 6 coupling (0 when the coupling is off)"),
    Slot("A1", 8, kind="derived", doc="a1..a8 of Eq. 11"),
    Slot("GE_ZSTAR2", unit="m^2", kind="derived", doc="squared pole height rho r^2 / 16"),
    Slot("WIND_BC", 6, kind="derived", doc="beta_i cos(phase_i)"),
    Slot("WIND_BS", 6, kind="derived", doc="beta_i sin(phase_i)"),
    # Reciprocals the kernels multiply by (divisions are slow in the hot loop).
    Slot("INV_M", unit="1/kg", kind="derived", doc="1 / m"),
    Slot("INV_DET1", kind="derived", doc="1 / (1 + m zG^2), roll/y pair of Eq. 6"),
    Slot("INV_DET2", kind="derived", doc="1 / (1 - m zG^2), pitch/x pair"),
    Slot("INV_KF", kind="derived", doc="1 / kf"),
    Slot("INV_KM", kind="derived", doc="1 / km"),
    # --- the arm's state, written by arm.update at every RK4 stage (zero without an arm) ---
    Slot("ARM_T", unit="s", kind="state", doc="time of the last update"),
    Slot("ARM_CUR", type="count", kind="state", doc="profile segment the last update was in"),
    Slot("ARM_D1", unit="m", kind="state", doc="extension d1"),
    Slot("ARM_MP", unit="kg", kind="state", doc="attached payload mass"),
    Slot("ARM_ACC", unit="m/s^2", kind="state", doc="the arm's reaction along the thrust axis (specific force)"),
    Slot("ARM_JX", unit="1/s", kind="state", doc="(d/dt Ixx) / Ixx"),
    Slot("ARM_JY", unit="1/s", kind="state", doc="(d/dt Iyy) / Iyy"),
    # --- the wind velocity of gusts and turbulence, written by the engine every control period ---
    Slot("WV_X", unit="m/s", kind="state", doc="wind velocity x, world frame, held over the period"),
    Slot("WV_Y", unit="m/s", kind="state", doc="wind velocity y"),
    Slot("WV_Z", unit="m/s", kind="state", doc="wind velocity z"),
    # --- the plant model ([plant], qmadrc.rigid; primary, written by rigid.apply after plant.pack) ---
    Slot("RIGID_ON", type="switch", doc="1: the rigid-body plant (qmadrc.rigid) replaces Eqs. 6, 11"),
    Slot("COM_PRINTED", type="switch", doc="1: Eq. 6's coupling transcribed from the printed z-down axes (plant.com_form)"),
    Slot("AERO_HUB", type="switch", doc="1: the rigid body's translational drag and wind act at the rotor hub (plant.aero_at)"),
    # --- the arm as a floating-base multibody on the rigid plant (qmadrc.multibody; primary, written
    # by multibody.pack; each link's profile and the payloads follow the fixed layout from SIZE) ---
    Slot("CH_ON", type="switch", doc="1: the arm is a serial chain on the rigid plant (qmadrc.multibody)"),
    Slot("CH_N", type="count", doc="links in the chain (1..NLINK)"),
    Slot("CH_MB", unit="kg", doc="the frame's mass without the chain and payloads"),
    Slot("CH_CB", 3, unit="m", doc="the frame's CoM without the chain, body axes from the hub O"),
    Slot("CH_JB", 6, unit="kg m^2", doc="the frame's inertia without the chain about O (xx yy zz xy xz yz, body axes)"),
    Slot("CH_JOINT", NLINK, type="switch", doc="per link: 0 prismatic, 1 revolute joint"),
    Slot("CH_AXIS", 3 * NLINK, doc="per link: the joint's unit axis in the parent's frame"),
    Slot("CH_ORIGIN", 3 * NLINK, unit="m", doc="per link: the joint's position in the parent's frame"),
    Slot("CH_LM", NLINK, unit="kg", doc="per link: mass"),
    Slot("CH_LC", 3 * NLINK, unit="m", doc="per link: CoM in the link's frame"),
    Slot("CH_LI", 6 * NLINK, unit="kg m^2", doc="per link: inertia about its CoM, link frame (xx yy zz xy xz yz)"),
    Slot("CH_TIPOFF", 3, unit="m", doc="the tip (where payloads attach) in the last link's frame"),
    Slot("CH_NK", NLINK, type="count", doc="per link: knots of its profile"),
    Slot("CH_K0", NLINK, type="count", doc="per link: index in P of its knot times (its positions follow)"),
    Slot("CH_SHAPE", NLINK, type="count", doc="per link: 0 piecewise linear, 1 minimum jerk between knots"),
    Slot("CH_PL0", type="count", doc="index in P of the first payload's (mass, grasp, release)"),
    Slot("CH_CUR", NLINK, type="count", kind="state", doc="per link: profile segment of the last update"),
    Slot("CH_FRESH", type="switch", kind="state", doc="1: the CH_ state below holds CH_Q.. and ARM_MP (0 when packed)"),
    Slot("CH_HOLD", 2, unit="s", kind="state", doc="[from, until): the times around the last update at which nothing moves or changes"),
    Slot("CH_Q", NLINK, kind="state", doc="per link: joint position (m or rad)"),
    Slot("CH_QD", NLINK, kind="state", doc="per link: joint rate (m/s or rad/s)"),
    Slot("CH_QDD", NLINK, kind="state", doc="per link: joint acceleration (m/s^2 or rad/s^2)"),
    Slot("CH_C", 3, unit="m", kind="state", doc="the system's CoM G from O, body axes"),
    Slot("CH_CD", 3, unit="m/s", kind="state", doc="its rate in the body frame"),
    Slot("CH_CDD", 3, unit="m/s^2", kind="state", doc="its acceleration in the body frame"),
    Slot("CH_JG", 6, unit="kg m^2", kind="state", doc="the composite inertia about G, body axes (xx yy zz xy xz yz)"),
    Slot("CH_JGI", 6, unit="1/(kg m^2)", kind="state", doc="its inverse"),
    Slot("CH_JGD", 6, unit="kg m^2/s", kind="state", doc="its rate in the body frame"),
    Slot("CH_H", 3, unit="kg m^2/s", kind="state", doc="angular momentum about G of the chain's motion relative to the frame"),
    Slot("CH_HD", 3, unit="kg m^2/s^2", kind="state", doc="its rate in the body frame"),
    Slot("CH_TIP", 3, unit="m", kind="state", doc="the tip from O, body axes"),
    # --- the rotor spin-up reaction on the rigid plant ---
    Slot("SPIN_ON", type="switch", doc="1: a change of the rotors' net speed turns the body back (rigid plant)"),
    Slot("SPIN_PREV", unit="rad/s", kind="state", doc="the rotors' net speed Omega_r of the last period (NaN: none yet)"),
    # --- rotor dynamics between the mixer and the plant (qmadrc.actuators) ---
    Slot("ACT_ON", type="switch", doc="1: the rotor speeds are states behind a lag, slew limit, delay or quantiser"),
    Slot("ACT_TAU", unit="s", doc="motor time constant (0: an instant motor)"),
    Slot("ACT_SLEW", unit="rad/s^2", doc="largest rate of change of a rotor's speed (0: none)"),
    Slot("ACT_DELAY", type="count", doc="command delay, control periods"),
    Slot("ACT_RES", type="count", doc="command levels between zero and full speed (0: continuous)"),
    Slot("ACT_H", unit="s", doc="the RK4 step the lag's constants below are for (packed with them by qmadrc.actuators.pack)"),
    Slot("ACT_E1", doc="exp(-h/tau)"),
    Slot("ACT_C1", doc="mean of exp(-t/tau) over a step"),
    Slot("ACT_C2", doc="mean of exp(-2t/tau) over a step"),
    Slot("ACT_W", 4, unit="rad/s", kind="state", doc="the four rotor speeds (NaN: before the first period)"),
    # --- a sine at the plant's input, unseen by the controller (qmadrc.analysis.sine_injection) ---
    Slot("PROBE_ON", type="switch", doc="1: the probe's sine is added to the input the rotors are asked for"),
    Slot("PROBE_IN", type="count", doc="the input it is added to (0..3: U1..U4)"),
    Slot("PROBE_AMP", unit="N or N m", doc="its amplitude"),
    Slot("PROBE_W", unit="rad/s", doc="its angular frequency"),
)


# The controller block ``C`` (the engine's, for every kind; qmadrc.controllers.base takes its
# index constants C_KIND, C_USE_G, ... and C_SIZE from it).
K_SIZE = 16
CONTROL: tuple = (
    Slot("KIND", type="count", doc="the kind's CODE (qmadrc.controllers.REGISTRY)"),
    Slot("USE_G", type="switch", doc="the altitude input gain includes G(z) of the model"),
    Slot("BSCALE", 4, doc="input-gain multipliers per channel (1 = the model's gain)"),
    Slot("K", K_SIZE, doc="the kind's own block (its pack writes it)"),
    # The position outer loop of a mission (qmadrc.controllers.position, qmadrc.missions).
    Slot("MIS_ON", type="switch", doc="the position loop flies a mission"),
    Slot("MIS_KP", unit="1/s^2", doc="position loop's kp"),
    Slot("MIS_KD", unit="1/s", doc="position loop's kd"),
    Slot("MIS_TILT", unit="rad", doc="largest tilt the position loop asks for"),
    Slot("MIS_ESO", type="switch", doc="1: an extended state observer per axis (ADRC), 0: PD on the measured position"),
    Slot("MIS_PHI", 9, doc="the x/y observer's discrete Phi (row-major)"),
    Slot("MIS_GAM", 9, doc="the x/y observer's discrete Gam (row-major)"),
    Slot("MIS_EVERY", type="count", doc="control periods between the position loop's updates (1: every period)"),
)


def indices(slots) -> dict[str, int]:
    """Each slot's first index in a vector laid out in the order of ``slots``, and ``SIZE``.

    Parameters
    ----------
    slots : sequence of Slot
        The declaration, in layout order.

    Returns
    -------
    dict of str to int
        {slot name: first index}, and ``"SIZE"``: the vector's length.

    Raises
    ------
    ValueError
        If a name is declared twice.
    """
    out, i = {}, 0
    for s in slots:
        if s.name in out:
            raise ValueError(f"slot {s.name!r} declared twice")
        out[s.name] = i
        i += s.size
    out["SIZE"] = i
    return out


INDEX: dict[str, int] = indices(PLANT)
globals().update(INDEX)  # M = 0, GRAV = 1, ..., SIZE: the constants the kernels read
ARM_PROGRAM = INDEX["SIZE"]  # knot times (ARM_NK), extensions (ARM_NK), then (mass, grasp, release) per payload


def pack_sources(vec, slots, roots: dict) -> None:
    """Write every slot that declares a ``source`` from it: the dotted path's value under ``roots``
    (a switch from a bool as 1.0 or 0.0, a vector slot from a sequence of its size).

    Parameters
    ----------
    vec : numpy.ndarray
        The vector to write, laid out as ``slots``.
    slots : sequence of Slot
        The declaration.
    roots : dict
        Root name -> object (``{"vehicle": ..., "disturbances": ...}``).
    """
    for i, size, root, path in _sources(tuple(slots)):
        v = roots[root]
        for a in path:
            v = getattr(v, a)
        if size == 1:
            vec[i] = float(v)
        else:
            vec[i:i + size] = v


@lru_cache(maxsize=8)
def _sources(slots: tuple) -> tuple:
    """(index, size, root, attribute path) of each slot of a declaration that names a source."""
    idx = indices(slots)
    return tuple((idx[s.name], s.size, s.source.split(".")[0], tuple(s.source.split(".")[1:]))
                 for s in slots if s.source)


def check_types(vec, slots, what: str, prefix: str = "") -> None:
    """Refuse a packed vector whose switches are not 0 or 1 or whose counts are not whole numbers
    (a packing bug, not a user's input: the message names the slot), so that a float vector
    keeps the types its declaration states.

    Parameters
    ----------
    vec : numpy.ndarray
        The packed vector.
    slots : sequence of Slot
        Its declaration.
    what : str
        The vector's name in the message ("P", "C").
    prefix : str, default ""
        Put before a slot's name in the message ("C_" gives ``C[C_KIND]``).

    Raises
    ------
    ValueError
        Naming the first slot whose value breaks its type.
    """
    sw, cnt = _typed(tuple(slots))
    v = np.asarray(vec)
    a, c = v[sw], v[cnt]
    if np.all((a == 0.0) | (a == 1.0)) and np.all(np.isfinite(c) & (c == np.floor(c))):
        return  # (the common case, once per compile: two vector tests, not a Python loop)
    idx = indices(slots)
    for s in slots:
        if s.type == "real":
            continue
        for j in range(idx[s.name], idx[s.name] + s.size):
            x = float(vec[j])
            ok = x in (0.0, 1.0) if s.type == "switch" else (x == int(x) if math.isfinite(x) else False)
            if not ok:
                raise ValueError(f"{what}[{prefix}{s.name}] = {x!r}: a {s.type} must be "
                                 + ("0 or 1" if s.type == "switch" else "a whole number"))


@lru_cache(maxsize=8)
def _typed(slots: tuple) -> tuple:
    """The indices of a declaration's switches and of its counts (int64 arrays)."""
    idx = indices(slots)
    sw = [j for s in slots if s.type == "switch" for j in range(idx[s.name], idx[s.name] + s.size)]
    cnt = [j for s in slots if s.type == "count" for j in range(idx[s.name], idx[s.name] + s.size)]
    return np.array(sw, dtype=np.int64), np.array(cnt, dtype=np.int64)


def table(slots=PLANT) -> str:
    """The layout as a Markdown table (index range, name, unit, kind, type, source, doc), one row per slot.

    Parameters
    ----------
    slots : sequence of Slot, default PLANT
        The declaration to print.

    Returns
    -------
    str
    """
    rows = ["| index | name | unit | kind | type | packed from | meaning |", "|---|---|---|---|---|---|---|"]
    for s in slots:
        i = INDEX[s.name] if slots is PLANT else indices(slots)[s.name]
        where = f"{i}" if s.size == 1 else f"{i}..{i + s.size - 1}"
        src = f"`{s.source}`" if s.source else ""
        rows.append(f"| {where} | `{s.name}` | {s.unit} | {s.kind} | {s.type} | {src} | {s.doc} |")
    return "\n".join(rows)


# State indices (Eq. 11 order).
PHI, DPHI, THETA, DTHETA, PSI, DPSI, Z, DZ, X, DX, Y, DY = range(12)
STATE_NAMES = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "z", "dz", "x", "dx", "y", "dy")


def document() -> str:
    """docs/layout.md: the packed blocks' layouts, generated from their declarations (a test
    checks the file is this text, so the documentation cannot drift from the code).

    Returns
    -------
    str
    """
    return "\n".join([
        "# Packed block layouts",
        "",
        "Generated from the declarations (`python -m qmadrc._layout > docs/layout.md`); do not edit by hand.",
        "Each slot is declared once (`qmadrc._layout.Slot`: name, size, unit, kind, type, doc); its index",
        "constant and the block's size follow from the order of the declaration.",
        "",
        "## The plant block `P` (`qmadrc._layout.PLANT`)",
        "",
        "Index constants are the names (`L.M`, `L.DRAG`, ...). An arm's programme follows from index "
        f"`SIZE` = {INDEX['SIZE']}.",
        "",
        table(PLANT),
        "",
        "## The controller block `C` (`qmadrc._layout.CONTROL`)",
        "",
        "Index constants are `C_` and the name (`C_KIND`, `C_K`, ...); `C_SIZE` = "
        f"{indices(CONTROL)['SIZE']}. A kind's own block is `C[C_K:C_K + K_SIZE]`.",
        "",
        table(CONTROL),
        "",
        "The sensor block is typed, one field per setting (`qmadrc.sensors.SensorBlock`), and the reference,",
        "run and output blocks are named tuples of arrays (`qmadrc.engine`).",
        "",
    ])


if __name__ == "__main__":
    print(document(), end="")

