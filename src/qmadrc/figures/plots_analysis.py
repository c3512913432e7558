"""Figures of the frequency analysis (qmadrc.analysis): Bode of each loop with its margins, |S|
and |T|, Nyquist, and the roll-pitch loop's stability against the gyroscopic term. No pyplot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..studies import analysis
from . import figstyle
from .figstyle import FIGSIZE
from .plots import describe

__all__ = ["fig_loop", "fig_nyquist", "fig_gyro", "analysis_figures"]


def _resp(sys, w):
    import control

    return np.asarray(control.frequency_response(sys, w).complex).ravel()


def fig_loop(loop, m: dict, scenario=None, state: str | None = None) -> Figure:
    """Bode magnitude and phase of L with the crossover, gain and phase margins marked, and
    |S|, |T| below; ``state``: the operating point analysed (``analysis.describe``).

    Parameters
    ----------
    loop : qmadrc.analysis.Loop
        One channel's loop.
    m : dict
        Its margins (:func:`qmadrc.analysis.margins`).
    scenario : qmadrc.scenario.Scenario or None, default None
        For the caption.
    state : str or None, default None
        The operating point in words.

    Returns
    -------
    matplotlib.figure.Figure
    """
    w = analysis.frequencies(loop.Tc)
    Lw = _resp(loop.L, w)
    Sw = _resp(loop.S, w)
    Tw = _resp(loop.T, w)
    mag = 20 * np.log10(np.abs(Lw))
    ph = np.degrees(np.unwrap(np.angle(Lw)))
    # Shown in the band around -180 at the crossover (the unwrapped phase may start a turn off).
    if m["crossover_rad_s"] is not None:
        k = int(np.argmin(np.abs(w - m["crossover_rad_s"])))
        ph += -360.0 * round((ph[k] + 180.0 - m["phase_margin_deg"]) / 360.0)
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[1] * 2.0))
        a1 = figstyle.axes(fig)
        a2 = figstyle.axes(fig, sharex=a1)
        a3 = figstyle.axes(fig, sharex=a1)
        a1.semilogx(w, mag, color="C0", label="|L|")
        a1.axhline(0.0, color="k", lw=0.8)
        a1.set_ylabel("|L| [dB]")
        a2.semilogx(w, ph, color="C0", label="arg L")
        a2.axhline(-180.0, color="k", lw=0.8)
        a2.set_ylabel("arg L [deg]")
        if m["crossover_rad_s"] is not None:
            wc = m["crossover_rad_s"]
            for ax in (a1, a2):
                ax.axvline(wc, color="C2", ls="--", lw=0.9)
            a2.annotate(f"phase margin {m['phase_margin_deg']:.1f} deg\nat {wc:.3g} rad/s", (wc, -180.0),
                        xytext=(8, 18), textcoords="offset points", fontsize=8, color="C2")
        if m["gain_margin_db"] is not None:
            gm = m["gain_margin_db"]
            # At the phase crossing whose |L| the margin is (a PID's low one has |L| > 1; a PD's
            # is at the Nyquist frequency, the grid's end).
            k = np.append(np.flatnonzero(np.diff(np.sign(ph + 180.0)) != 0), len(w) - 1)
            wp = w[k[np.argmin(np.abs(mag[k] + gm))]]
            a1.vlines(wp, -gm, 0.0, color="C3", lw=2.0, label=f"gain margin {gm:.1f} dB")
        a1.legend(loc="lower left")
        a3.semilogx(w, 20 * np.log10(np.abs(Sw)), color="C1", label=f"|S| (peak {m['sensitivity_peak']:.2f})")
        a3.semilogx(w, 20 * np.log10(np.abs(Tw)), color="C4", label="|T|")
        if m["bandwidth_rad_s"] is not None:
            a3.axvline(m["bandwidth_rad_s"], color="C4", ls=":", lw=0.9)
        a3.axhline(0.0, color="k", lw=0.8)
        a3.set_ylabel("[dB]")
        a3.set_xlabel("frequency [rad/s]")
        a3.legend(loc="lower left")
        figstyle.title(a1, f"{loop.channel}: the loop as implemented at {1 / loop.Tc:g} Hz (b = {loop.b:.4g}, "
                   f"true {loop.b_true:.4g})")
        for ax in (a1, a2):
            ax.tick_params(labelbottom=False)
        return figstyle.finish(fig, describe(scenario, loop.channel), [
            "L = C P broken at the plant input; discrete, with the zero-order hold; up to the Nyquist "
            "frequency."] + _state(state), grid=[[[(a1, 1.0), (a2, 1.0), (a3, 1.0)]]])


def _state(state):
    return [f"Linearised at {state}."] if state else []


def fig_nyquist(loops: dict, scenario=None, state: str | None = None) -> Figure:
    """Nyquist plots of the four loops near -1, with the unit circle around -1 for scale.

    Parameters
    ----------
    loops : dict
        {channel: qmadrc.analysis.Loop}.
    scenario : qmadrc.scenario.Scenario or None, default None
        For the caption.
    state : str or None, default None
        The operating point in words.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0] * 1.6, FIGSIZE[1] * 1.6))
        cells = [[], []]
        for i, (ch, lp) in enumerate(loops.items()):
            ax = figstyle.axes(fig)
            w = analysis.frequencies(lp.Tc, 4000)
            Lw = _resp(lp.L, w)
            ax.plot(Lw.real, Lw.imag, color="C0", lw=1.2, label="L(e^{jwT}), w > 0")
            ax.plot(Lw.real, -Lw.imag, color="C0", lw=0.8, ls=":")
            ax.plot([-1.0], [0.0], "r+", ms=10, label="-1")
            th = np.linspace(0, 2 * math.pi, 200)
            ax.plot(-1 + np.cos(th), np.sin(th), color="0.6", lw=0.7, ls="--")
            ax.set_xlim(-3.0, 1.5)
            ax.set_ylim(-2.25, 2.25)
            ax.set_aspect("equal", adjustable="box")
            ax.set_title(ch, fontsize=10)
            ax.set_xlabel("Re L")
            ax.set_ylabel("Im L")
            if i == 0:
                ax.legend(loc="lower left", fontsize=7)
            cells[i // 2].append([(ax, 1.0)])
        return figstyle.finish(fig, describe(scenario), ["Near -1 only; the dashed circle has radius 1 around -1."]
                       + _state(state), grid=cells, suptitle="Nyquist plots of the four loops", suptitle_size=11)


def fig_gyro(scenario, omega_max: float | None = None, limit: float | None = None, at: float = 0.0,
             state: str | None = None) -> Figure:
    """The coupled roll-pitch loop against Omega_r, in hover at time ``at``: its spectral radius
    (with the limit marked) and its eigenvalues in the z plane, coloured by Omega_r.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario (an ADRC controller).
    omega_max : float or None, default None
        Omega_r is swept over [-omega_max, omega_max], rad/s (None: twice the limit, or 1000
        without one).
    limit : float or None, default None
        The stability limit, rad/s (None: computed by
        :func:`qmadrc.analysis.gyro_stability_limit`).
    at : float, default 0.0
        The time of the operating point, s.
    state : str or None, default None
        The operating point in words.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if limit is None:
        limit = analysis.gyro_stability_limit(scenario, at=at)
    top = omega_max or (2.0 * limit if limit else 1000.0)
    om = np.linspace(-top, top, 241)
    cp = scenario.compile(log_every=0)
    eig = [np.linalg.eigvals(analysis.roll_pitch_closed_loop(scenario, o, at, cp)) for o in om]
    rad = np.array([np.max(np.abs(e)) for e in eig])
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[1] * 2.1))
        ax = figstyle.axes(fig)
        ax2 = figstyle.axes(fig)
        ax.plot(om, rad, color="C0", label="largest |eigenvalue| of the closed loop")
        ax.axhline(1.0, color="k", lw=0.8)
        if limit:
            for s in (-1, 1):
                ax.axvline(s * limit, color="C3", ls="--", lw=0.9)
            ax.text(limit, 1.0, f"  |Omega_r| = {limit:.4g} rad/s", color="C3", fontsize=8, va="top")
        ax.set_xlabel("rotor-speed sum Omega_r [rad/s]")
        ax.set_ylabel("spectral radius")
        ax.legend(loc="upper center")
        figstyle.title(ax, f"Roll and pitch coupled by the gyroscopic term (Jr = {scenario.vehicle.Jr:g} kg m^2)")
        th = np.linspace(0, 2 * math.pi, 400)
        ax2.plot(np.cos(th), np.sin(th), color="k", lw=0.8)
        pts = np.concatenate(eig)
        col = np.repeat(np.abs(om), [len(e) for e in eig])
        ax2.scatter(pts.real, pts.imag, c=col, s=4, cmap="viridis")
        # The eigenvalues that leave the circle come from near z = 1 (the slow poles): zoom there.
        near = pts[np.abs(pts - 1.0) < 0.2]
        if near.size:
            ax2.set_xlim(min(near.real.min(), 0.95) - 0.01, max(near.real.max(), 1.0) + 0.02)
            h = max(abs(near.imag).max(), 0.02) * 1.2
            ax2.set_ylim(-h, h)
        ax2.set_xlabel("Re z")
        ax2.set_ylabel("Im z")
        ax2.set_title(f"closed-loop eigenvalues near z = 1 and the unit circle;\ncoloured by |Omega_r| from 0 "
                      f"(dark) to {top:.3g} rad/s (light)", fontsize=9)
        return figstyle.finish(fig, describe(scenario), [
            "Linearised at hover: -a2 dtheta Omega_r in roll, +a4 dphi Omega_r in pitch, each channel's "
            "ESO and PD at the control rate. Above 1: unstable."] + _state(state), grid=[[[(ax, 1.0)]], [[(ax2, 1.0)]]])


def analysis_figures(scenario, loops: dict, margins: dict, outdir, limit=None, at: float = 0.0,
                     state: str | None = None) -> list[Path]:
    """The analysis' figures into ``outdir``: one Bode per loop, the Nyquist plots and, for the
    ADRC, the gyroscopic coupling, each noting ``state`` (the operating point at time ``at``).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario analysed.
    loops : dict
        {channel: qmadrc.analysis.Loop}.
    margins : dict
        {channel: dict} of their margins.
    outdir : str or os.PathLike
        The folder (created).
    limit : float or None, default None
        The gyroscopic stability limit, rad/s, if known.
    at : float, default 0.0
        The time of the operating point, s.
    state : str or None, default None
        The operating point in words.

    Returns
    -------
    list of pathlib.Path
        The files written: ``loop_<channel>.png``, ``nyquist.png`` and, for the ADRC,
        ``gyro_coupling.png``.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(f"loop_{ch}.png", lambda ch=ch: fig_loop(loops[ch], margins[ch], scenario, state)) for ch in loops]
    jobs.append(("nyquist.png", lambda: fig_nyquist(loops, scenario, state)))
    if analysis.observer_law(scenario):
        jobs.append(("gyro_coupling.png", lambda: fig_gyro(scenario, limit=limit, at=at, state=state)))
    paths = []
    for name, make in jobs:
        fig = make()
        with figstyle.style():
            fig.savefig(out / name, dpi=fig.dpi, format="png", pil_kwargs={"compress_level": 3})
        paths.append(out / name)
    return paths
