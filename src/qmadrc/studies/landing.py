"""The paper's landing point (Section IV.A, Fig. 5: a bounce is "undesirable during landing"):
the open-loop drop of Fig. 5 against closed-loop landings from 2 m through the ground effect.

>>> from qmadrc.landing import landing_runs
>>> runs = landing_runs()                # label -> (scenario, result, landing metrics)
>>> sorted(runs)[0]
'ADRC, G(z) in its input gain'
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..control import kinds as controllers
from ..sim import engine
from ..sim.metrics import cushion_height, landing_metrics
from ..figures import figstyle
from ..figures.figstyle import FIGSIZE
from ..figures.plots import describe
from ..config.scenario import Scenario, fig5, paper


def landing_scenario(kind: str = "adrc", bhat_ground_effect: bool = True, height: float = 2.0) -> Scenario:
    """Hover at ``height`` for 6 s, then a mission landing at 0.5 m/s through the ground effect; no
    wind. (The run starts in mid-air with the observers' disturbance estimates at zero, so the
    ADRC sags until its observer has found gravity; the hold lets that settle before the descent.)

    Parameters
    ----------
    kind : str, default "adrc"
        The controller kind (``controller.kind``).
    bhat_ground_effect : bool, default True
        Whether the controller's altitude input gain includes G(z)
        (``controller.bhat_ground_effect``).
    height : float, default 2.0
        The hover height, m.

    Returns
    -------
    qmadrc.scenario.Scenario
        The paper's scenario so changed, 16 s long.
    """
    return paper().updated({
        "name": f"landing_{kind}", "description": f"{kind} landing from {height:g} m through the ground effect",
        "disturbances": {"wind": False},
        "controller": {"kind": kind, "bhat_ground_effect": bhat_ground_effect},
        "initial": {"z": height},
        "simulation": {"duration": 16.0},
        "mission": {"waypoints": [[0.0, 0.0, height, 0.0]], "takeoff": False, "hold": 6.0, "land": True,
                    "landing_speed": 0.5},
    })


def landing_runs() -> dict:
    """{label: (scenario, result, landing metrics)} for Fig. 5's open-loop drop, ADRC with and
    without G(z) in its altitude input gain, and PD (gravity fed forward, G(z) in its gain)."""
    cases = {"Fig. 5 open loop (U1 = 0.95 m g, from 1 m)": fig5(),
             "ADRC, G(z) in its input gain": landing_scenario("adrc", True),
             "ADRC, no ground-effect model": landing_scenario("adrc", False),
             "PD, G(z) in its input gain": landing_scenario("pd", True)}
    out = {}
    for label, s in cases.items():
        r = engine.run(s.compile(), s)
        out[label] = (s, r, landing_metrics(r.t, r["z"], r["dz"], cushion=cushion_height(s)))
    return out


def fig_landing(runs: dict) -> Figure:
    """Skid height against time for each run of :func:`landing_runs`, side by side with the
    landing metrics in the titles.

    Parameters
    ----------
    runs : dict
        {label: (scenario, result, landing metrics or None)}, as :func:`landing_runs` returns.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with figstyle.style():
        fig = figstyle.figure((min(3.6 * len(runs), 17.0) + 0.6, FIGSIZE[1] * 1.1))
        cells = []
        for i, (label, (s, r, m)) in enumerate(runs.items()):
            ax = figstyle.axes(fig)
            ax.axhspan(-0.05, 0.0, color="0.8")
            ax.axhline(0.0, color="k", lw=1.0)
            c = cushion_height(s)
            if c > 0:
                ax.axhspan(0.0, c, color="C1", alpha=0.08, lw=0, label=f"G > 1.05 below {c:.2f} m")
            figstyle.plot(ax, r.t, r["z"], color=f"C{i}", label="skid height z")
            if "z_ref" in r and controllers.closed_loop(s.controller.kind):
                figstyle.plot(ax, r.t, r["z_ref"], color="0.4", ls="--", lw=1.0, label="z_ref")
            if m is None:
                head = "never comes down"
            else:
                how = "touches" if m["contact"] else "held up by the cushion"
                head = (f"{how} at {m['touchdown_speed']:.2f} m/s; {m['bounce_count']} bounce(s), "
                        f"highest {m['max_bounce_height'] * 100:.1f} cm")
            figstyle.title(ax, f"{label}\n{head}", width=48)
            ax.title.set_fontsize(8.5)
            ax.set_xlabel("time t [s]")
            if i == 0:
                ax.set_ylabel("skid height z [m]")
            ax.set_ylim(-0.05, max(float(np.max(r["z"])) * 1.08, 0.5))
            ax.legend(loc="upper right", fontsize=7)
            cells.append([(ax, 1.0)])
        return figstyle.finish(fig, describe(paper().updated({"disturbances": {"wind": False}})),
                       ["Closed loops: a 0.5 m/s mission landing after 6 s of hover at 2 m (trapezoidal profile). "
                        "Bounce: rising more than 1 cm above the lowest point before it after touchdown."],
                       grid=[cells], suptitle="Landing through the ground effect", suptitle_size=11)
