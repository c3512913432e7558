"""A controller kind of your own: a template to copy (here, the built-in PD again, as ``my_pd``).

Copy this file, rename ``NAME``, change the law in ``command``, and use it from a scenario::

    [controller]
    kind = "my_pd"
    plugin = "my_pd.py"    # relative to the scenario file
    kp = {roll = 80.0}

or from Python::

    import qmadrc.controllers
    qmadrc.controllers.load_plugin("my_pd.py")   # or register(module) for a module you imported

qmadrc checks the module against the contract of ``qmadrc.controllers.base`` (numbered 1-10
there) when it registers it, and says by name what is missing. What the loop gives a kind:
the measurements ``ym`` (never the true state), the observer's estimates ``xh``, the
references, the inverse input gains of its model of the vehicle and that model's parameters.

This module gives exactly the built-in PD's numbers (``tests/test_controllers.py`` checks the
log bit for bit): the PD per channel on the measured outputs and rates, gravity fed forward,
the model's input gains inverted.
"""

from __future__ import annotations

from numba import njit

from qmadrc import _layout as L
from qmadrc.channels import INPUT, NAMES, STATE
from qmadrc.controllers.base import C_K, GAIN_KEYS, pd_text, table2_pd

# 1. The name a scenario selects it by (controller.kind). Its CODE is given by register().
NAME = "my_pd"

# 3. Its own [controller] keys, and only those: here kp, kd and their alternative
#    controller_bandwidth, the built-in PD's (Table 2's values by default). A key of your own is
#    a qmadrc.fields.Key, e.g. Key("kf", 0.5, lambda key, v, cur: number(key, v, 0.0, 10.0)).
KEYS = list(GAIN_KEYS)

# 9. The studies it supports: "analysis" (qmadrc analyze), with law() below; "tuning" would need
#    the ADRC's structure (the tuner moves the observer gains with kp and kd).
SUPPORTS = frozenset({"analysis"})

# 7. Extra logged columns (at most 4, with a log(XC, out) function): none here.
COLUMNS = ()

# Its 16 slots of the controller vector C, from C_K: kp per channel, then kd per channel.
K_KP = C_K
K_KD = C_K + 4


# 4. Its parameters from its configuration (its keys as attributes) into C[C_K:C_K + 16].
def pack(config, C) -> None:
    for i, ch in enumerate(NAMES):
        C[K_KP + i] = config.kp[ch]
        C[K_KD + i] = config.kd[ch]


# 5. The law, compiled. ym: the 12 measured states (phi, dphi, theta, dtheta, psi, dpsi, z, dz,
#    x, dx, y, dy); channel ch (roll, pitch, yaw, altitude) is measured at ym[STATE[ch]], its
#    rate at ym[STATE[ch] + 1], and drives the input U[INPUT[ch]] (U1 is the thrust). ib: the
#    inverse input gains of the model; Pn[L.GRAV]: the model's gravity. Write U1..U4 into U.
@njit(cache=True, error_model="numpy")
def command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    for ch in range(4):
        j = STATE[ch]
        u0 = C[K_KP + ch] * (r[ch] - ym[j]) + C[K_KD + ch] * (dr[ch] - ym[j + 1])
        if ch == 3:
            u0 += Pn[L.GRAV]  # the altitude channel holds the model's weight
        U[INPUT[ch]] = u0 * ib[ch]


# 6. (Optional) after(C, XC, ym, r, dr, U, Ua, b, Tc), compiled: a state update once the applied
#    inputs Ua are known (an integrator with anti-windup keeps its state in XC[ch, 0..1]).
#    A PD has no state, so there is none here.


# 8. What the figures' captions say of it, and its gains, for the channels a figure shows.
def describe(config, channels) -> str:
    return f"my PD, a plug-in ({config.rate_hz:g} Hz); {gains(config, channels)}"


def gains(config, channels) -> str:
    lead = f"{channels[0]} gains " if len(channels) == 1 else "gains "
    tag = " (Table 2 PD gains)" if table2_pd(config, channels) else " (not Table 2's PD gains)"
    return lead + pd_text(config, channels) + tag


# 9. For "analysis": the channel's law as the frequency analysis models it (a PD on the measured
#    output and rate: form "state"; a law on the observer's estimates: form "observer").
def law(config, channel) -> dict:
    return {"form": "state", "kp": config.kp[channel], "kd": config.kd[channel], "ki": 0.0}
