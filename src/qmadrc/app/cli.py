"""Command line: ``qmadrc simulate | figures | tune | assess | analyze | compare | animate | serve | export-c |
scenario show|check``.

Exit codes: 0 done; 2 bad input (nothing written); 3 the simulation diverged (``simulate``
writes the run up to it into ``<out>.diverged/``, leaving ``--out`` alone; the others write
nothing); 4 the design is infeasible (``tune`` still writes its best design, ``assess``
reports it); 130 interrupted by Ctrl-C, 143 by SIGTERM (nothing written, except that an
interrupted ``tune`` writes the best design so far).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import signal
import sys
import threading
import time
import warnings

from .. import __version__
from ..model import arm
from ..blocks.channels import BY_NAME
from .._output import check_out, staged
from ..errors import ParameterError, ScenarioError, ScenarioWarning, SimulationDiverged
from ..config.scenario import PRESETS, Scenario, show_toml
# cli_shared holds what the subcommand modules share with this one (they never import cli); the
# helpers keep their old private spelling here, so that the commands below read as before.
from .cli_shared import Terminated
from .cli_shared import cold as _cold
from .cli_shared import helper as _helper
from .cli_shared import load_scenario as _load
from .cli_shared import start_precompiling as _start_precompiling
from .cli_shared import stop_precompiling as _stop_precompiling


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class _Progress:
    """Progress of a long run on stderr: a line every 5 s at most, with the time left."""

    def __init__(self):
        self.t0 = time.perf_counter()
        self.last = self.t0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if now - self.last < 5.0 or done <= 0:
            return
        self.last = now
        left = (now - self.t0) * (total - done) / done
        _say(f"  ... {100.0 * done / total:.0f} % of the run, about {left:.0f} s left")


# Measured on 2 cores with the compiling process (qmadrc._precompile): a plain run's kernel, the
# kernel with everything (an arm, wind additions, faults, the rigid body or a mission).
_COMPILE_SECONDS = {True: 5, False: 10}
_COMPILE_NOTICE = ("compiling the simulation kernel (the first run after an install or an update; about "
                   "{} s on 2 cores, then cached on disk) ...")
# With the cache warm but for this variant (a first run with an arm after plain ones, say).
_VARIANT_NOTICE = ("compiling the simulation kernel for {} (the first such run after an install or an update; "
                   "about {} s on 2 cores, then cached on disk) ...")
_VARIANTS = {"plain": "plain runs", "kinds": "plain runs of the controller kinds beyond adrc",
             "all": "runs with an arm, payloads, gusts, turbulence, faults, the rigid body or a mission"}
_NOTICE_DELAY = 1.5  # s: loading the kernels from the cache takes well under this
_noticed = []
def _run(scenario: Scenario, online_metrics: bool | None = None, problem=None):
    """Run ``scenario`` (``problem``: its compile, if done already); (result, wall time)."""
    from ..sim import engine

    t0 = time.perf_counter()
    _start_precompiling()  # (simulate starts it before reading its scenario)
    problem = scenario.compile() if problem is None else problem
    features = problem.features(False)  # (plain or not: metrics don't change it)
    plain = features is not engine.ALL
    if _helper:
        from . import _precompile

        _precompile.tell(_helper[0], _precompile.variant_of(features))
    # A first run waits for numba to compile the kernels: say so once, if it is slow to start,
    # and why: a cold cache, or this variant's first run. (A long run reports progress as soon
    # as the kernel runs, which cancels the notice.)
    timer = None
    if not _noticed and not engine.any_loaded():  # nothing compiled or loaded yet
        from ._precompile import variant_of

        notice = (_COMPILE_NOTICE.format(_COMPILE_SECONDS[plain]) if not _cold or _cold[0] else
                  _VARIANT_NOTICE.format(_VARIANTS[variant_of(features)], _COMPILE_SECONDS[plain]))
        timer = threading.Timer(_NOTICE_DELAY, lambda: (_noticed.append(True), _say(notice)))
        timer.daemon = True
        timer.start()
    report = _Progress()

    def progress(done, total):
        if done > 0 and timer is not None:
            timer.cancel()
        report(done, total)

    try:
        result = engine.run(problem, scenario, progress=progress, online_metrics=online_metrics)
    finally:
        if timer is not None:
            timer.cancel()
            timer.join()  # one thread again before simulate forks (the CSV's and figures' processes)
        _stop_precompiling()
    return result, time.perf_counter() - t0



def cmd_simulate(args) -> int:
    """``qmadrc simulate``: run a scenario; write its time series, metrics, scenario and figures.

    ``--out`` gets ``timeseries.csv``, ``metrics.json``, ``scenario.toml`` and, unless
    ``--no-figures``, ``figures/`` (the paper's, plus the arm's and the mission's where they
    apply), all at once when done; the channel metrics table goes to stdout. A run that
    diverges is written up to the divergence into ``<out>.diverged/`` instead (``--out`` left
    alone), with what diverged in its metrics.json's ``"diverged"``.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``scenario`` (a TOML file or None: the paper's experiment), ``preset``, ``set`` (list
        of ``KEY=VALUE``, :func:`qmadrc.cli_shared.load_scenario`), ``out``, ``force`` (replace an
        ``--out`` holding files qmadrc did not write), ``no_figures`` and ``warnings`` (list of
        str, set by :func:`main`: the scenario warnings said so far, kept in metrics.json). Sets
        ``diverged`` (the folder the diverged run went to, or None if it could not be written)
        before raising :class:`~qmadrc.errors.SimulationDiverged` for a divergence that carries the
        run so far.

    Returns
    -------
    int
        0.

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        Bad input (the scenario, a ``--set``, ``--out``); nothing is written; :func:`main`
        returns 2.
    qmadrc.errors.SimulationDiverged
        A run diverged (after writing ``<out>.diverged/``); :func:`main` returns 3.
    KeyboardInterrupt
        Ctrl-C (SIGTERM: its subclass ``Terminated``); :func:`main` returns 130 (143).
    """
    _start_precompiling()
    scenario = _load(args.scenario, args.preset, args.set)
    check_out(args.out, args.force)
    problem = scenario.compile()  # its refusals (e.g. of a --set) before anything is said or started
    _say(f"simulating '{scenario.name}' ({scenario.simulation.duration:g} s at "
         f"{scenario.controller.rate_hz:g} Hz, controller {scenario.controller.kind}) ...")
    drawer = None
    if not args.no_figures:
        from ._figproc import FigureProcess

        drawer = FigureProcess()  # imports matplotlib while this process simulates
    try:
        return _simulate(args, scenario, drawer, problem)
    finally:
        if drawer is not None:
            drawer.stop()


def _simulate(args, scenario, drawer, problem) -> int:
    t0 = time.perf_counter()
    try:
        result, wall = _run(scenario, problem=problem)
    except SimulationDiverged as e:
        if e.result is not None:
            args.diverged = _write_diverged(args, scenario, drawer, e, time.perf_counter() - t0)
        raise
    metrics, events = _write(args.out, args, scenario, drawer, result, wall)
    _say(f"wrote {args.out}/timeseries.csv, metrics.json, scenario.toml"
         + ("" if args.no_figures else ", figures/"))
    _print_metrics(metrics["channels"])
    if events is not None:
        _print_events(metrics["events"])
    for k in ("mission", "landing"):
        if k in metrics:
            print(f"{k}: " + ", ".join(f"{n} {_short(v)}" for n, v in metrics[k].items()))
    return 0


# The limit each state is held to (engine.diverged): the [simulation] key, or None for psi's fixed 1e6 rad.
_LIMITS = {"phi": "max_angle_deg", "theta": "max_angle_deg", "psi": None, "dphi": "max_rate",
           "dtheta": "max_rate", "dpsi": "max_rate", "z": "max_distance", "x": "max_distance",
           "y": "max_distance", "dz": "max_speed", "dx": "max_speed", "dy": "max_speed"}


def _write_diverged(args, scenario, drawer, e, wall) -> str | None:
    """Write the run up to the divergence ``e`` into ``<out>.diverged/`` like a finished run, with
    what diverged in metrics.json's "diverged"; --out is left alone. Returns what was written
    (for the message), or None if it could not be."""
    where = args.out.rstrip("/") + ".diverged"
    try:
        check_out(where, args.force)
    except ScenarioError as err:
        _say(f"qmadrc: the run up to the divergence is not written: {err}")
        return None
    limit = None
    if e.state_name in _LIMITS:
        key = _LIMITS[e.state_name]
        limit = ({"key": f"simulation.{key}", "value": getattr(scenario.simulation, key)} if key else
                 {"key": None, "value": 1e6})
    v = e.value
    diverged = {
        "time": e.time, "state": e.state_name,
        "value": v if v is None or math.isfinite(v) else str(v),  # JSON has no nan or inf: "nan", "inf"
        "limit": limit,
        "likely_causes": e.causes or [
            "the gains or the controller's model of the vehicle ([controller], [controller.model] against "
            "[vehicle]): no fault, gust, turbulence or payload event came before the stop"],
        "logged_until": float(e.result.t[-1]) if len(e.result) else None,
        "message": str(e),
    }
    _write(where, args, scenario, drawer, e.result, wall, diverged)
    return f"{where}/ (timeseries.csv up to t = {e.time:.4g} s, metrics.json, scenario.toml" + (
        "" if args.no_figures or len(e.result) < 2 else ", figures/") + ")"


def _write(out, args, scenario, drawer, result, wall, diverged=None):
    """metrics.json, timeseries.csv, scenario.toml and the figures of a run into ``out``, whole;
    (metrics, events). ``diverged``: what diverged, for a run that stopped there (its first key)."""
    from ..sim.metrics import channel_metrics, landing_and_mission_metrics

    drawn = drawer is not None and len(result) >= 2  # (a run diverged on its first period has nothing to draw)
    summary = len(result) >= 2
    metrics = {} if diverged is None else {"diverged": diverged}
    metrics["channels"] = channel_metrics(result) if summary else {}
    events = None
    if arm.active(scenario):
        from ..sim.metrics import event_metrics

        events = arm.events(scenario)
        metrics["events"] = event_metrics(result, events) if summary else []
    if summary:
        metrics |= landing_and_mission_metrics(scenario, result)
    metrics |= {
        "scenario": scenario.to_dict(),
        "run": {"wall_time_s": wall, "steps": len(result), "qmadrc_version": __version__,
                "python": platform.python_version(), "note": "wall time includes compilation on a cold cache"},
        "warnings": list(args.warnings),
    }
    with staged(out, args.force) as tmp:
        if drawn:
            from ..config.scenario import fig5

            _say("drawing figures ...")
            # The paper's drop test (Fig. 5) is not drawn for a mission (plots.PAPER_ONLY): not run.
            bounce = _run(fig5())[0] if scenario.mission is None else None
            (tmp / "figures").mkdir()
            drawer.draw(result, bounce, tmp / "figures")  # drawn there while this process writes the rest
        result.to_csv(tmp / "timeseries.csv")
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2))
        scenario.save(tmp / "scenario.toml")
        if drawn:
            if events is not None:
                from ..figures.plots_arm import arm_figures

                arm_figures(result, events, metrics["events"], tmp / "figures")
            if scenario.mission is not None:
                from ..figures.plots_mission import mission_figures

                mission_figures(result, [list(w) for w in scenario.mission.waypoints], tmp / "figures")
            drawer.wait()
    return metrics, events


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    return "-" if v is None else str(v)




def _fmt(v, scale=1.0, fmt="{:.3f}", none="-") -> str:
    """A table cell: ``v * scale`` formatted, or ``none`` for an undefined (None) value."""
    return none if v is None else fmt.format(v * scale)


def _print_events(evs: list) -> None:
    if not evs:
        return
    print(f"{'event':<24} {'time [s]':>8} {'altitude dip [cm]':>17} {'attitude peak [deg]':>19} "
          f"{'recovery [s]':>12} {'peak U1 [N]':>11}")

    def f(v, scale=1.0, fmt="{:.2f}"):
        return _fmt(v, scale, fmt)

    for e in evs:
        rec = "not back" if e["recovery_time"] is None else f(e["recovery_time"])
        # "payload[0]", "arm", or for a link's move "link 2": what the event moves or takes.
        what = " ".join(e["what"].split(" ")[:2 if e["kind"] == "move" else 1])
        print(f"{e['kind'] + ' ' + what:<24} {e['time']:>8.2f} {f(e['altitude_dip'], 100):>17} "
              f"{f(e['attitude_peak_deg']):>19} {rec:>12} {f(e['peak_control'], 1, '{:.1f}'):>11}")


def _print_metrics(ch: dict) -> None:
    f = _fmt

    print(f"{'channel':<9} {'rise s':>8} {'settle s':>9} {'overshoot %':>12} {'ss error':>10} "
          f"{'IAE':>8} {'max error':>10} {'dist. RMSE':>11} {'peak U':>8}")
    for name, m in ch.items():
        unit = BY_NAME[name].display_scale
        print(f"{name:<9} {f(m['rise_time']):>8} {f(m['settling_time']):>9} {f(m['overshoot_pct'], fmt='{:.1f}'):>12} "
              f"{f(m['steady_state_error'], unit, '{:.4f}'):>10} {f(m['iae'], unit):>8} "
              f"{f(m['max_error'], unit, '{:.4f}'):>10} "
              f"{f(m['disturbance_rmse']):>11} {f(m['peak_control']):>8}")
    print("(ss error, IAE and max error in deg for angles, m for altitude; step characteristics '-' where "
          "undefined: never settled, or the reference follows a profile)")


def cmd_figures(args) -> int:
    """``qmadrc figures``: run a scenario and the Fig. 5 drop; write the paper's figures.

    ``--out`` gets the PNG files of :func:`qmadrc.plots.paper_figures` (Figs. 2 and 5 left out
    for a scenario with a ``[mission]``, whose drop is not run), all at once when done.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``scenario`` (a TOML file or None: the paper's experiment), ``preset``, ``set`` (list
        of ``KEY=VALUE``, :func:`qmadrc.cli_shared.load_scenario`), ``out`` and ``force``.

    Returns
    -------
    int
        0.

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        Bad input (the scenario, a ``--set``, ``--out``); nothing is written; :func:`main`
        returns 2.
    qmadrc.errors.SimulationDiverged
        A run diverged; nothing is written; :func:`main` returns 3.
    KeyboardInterrupt
        Ctrl-C (SIGTERM: its subclass ``Terminated``); :func:`main` returns 130 (143).
    """
    from ._figproc import FigureProcess
    from ..config.scenario import fig5

    _start_precompiling()
    scenario = _load(args.scenario, args.preset, args.set)
    check_out(args.out, args.force)
    problem = scenario.compile()  # its refusals before anything is said or started
    drop = " and the Fig. 5 open-loop drop" if scenario.mission is None else ""
    _say(f"simulating '{scenario.name}'{drop} ...")
    drawer = FigureProcess()  # imports matplotlib while this process simulates
    try:
        result, _ = _run(scenario, problem=problem)
        bounce = _run(fig5())[0] if scenario.mission is None else None  # (plots.PAPER_ONLY)
        out = args.out
        with staged(out, args.force) as tmp:
            drawer.draw(result, bounce, tmp)
            drawer.wait()
            n = len(list(tmp.glob("*.png")))
    finally:
        drawer.stop()
    _say(f"wrote {n} figures to {out}/")
    return 0


def cmd_analyze(args) -> int:
    """``qmadrc analyze``: the loops' frequency analysis (python-control), linearised at ``--at``.

    ``--out`` gets ``margins.json`` (per channel: gain, phase and delay margins, crossover,
    bandwidth, sensitivity peak, noise gain, closed-loop stability; the operating point; for an
    observer-based law the roll-pitch gyroscopic stability limit) and, unless
    ``--no-figures``, ``figures/``; the margins table goes to stdout.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``scenario`` (a TOML file or None: the paper's experiment), ``preset``, ``set`` (list
        of ``KEY=VALUE``, :func:`qmadrc.cli_shared.load_scenario`), ``out``, ``force``,
        ``no_figures``, ``delay`` (float, s: an extra input delay, finite and >= 0) and ``at``
        (float, s: the time of the scenario whose vehicle, arm and payloads are analysed, 0 <= at
        <= simulation.duration).

    Returns
    -------
    int
        0.

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        Bad input (the scenario, ``--delay``, ``--at``, a controller kind the analysis does
        not cover, python-control missing); nothing is written; :func:`main` returns 2.
    KeyboardInterrupt
        Ctrl-C (SIGTERM: its subclass ``Terminated``); :func:`main` returns 130 (143).
    """
    try:
        from ..studies import analysis
        import control  # noqa: F401
    except ImportError as e:  # pragma: no cover - control is a dependency
        raise ScenarioError(f"qmadrc analyze needs python-control ({e}); pip install control") from None
    scenario = _load(args.scenario, args.preset, args.set)
    if not (args.delay >= 0 and math.isfinite(args.delay)):
        raise ScenarioError(f"--delay = {args.delay!r}: must be a finite number of seconds >= 0")
    T = scenario.simulation.duration
    if not (math.isfinite(args.at) and 0.0 <= args.at <= T):
        raise ScenarioError(f"--at = {args.at!r}: the time to analyse must be within the run, 0 <= --at <= "
                            f"simulation.duration = {T:g} s")
    analysis.check_kind(scenario)
    check_out(args.out, args.force)
    cp = scenario.compile(log_every=0)
    op = analysis.operating_point(scenario, args.at, cp)
    state = analysis.describe(op)
    _say(f"analysing the loops of '{scenario.name}' (controller {scenario.controller.kind}, "
         f"{scenario.controller.rate_hz:g} Hz) at {state} ...")
    lps = analysis.loops(scenario, args.delay, args.at, cp)
    margins = {ch: analysis.margins(lp) for ch, lp in lps.items()}
    report = {"channels": margins, "delay_s": args.delay, "operating_point": {**op, "description": state}}
    limit = None
    if analysis.observer_law(scenario):
        limit = analysis.gyro_stability_limit(scenario, at=args.at)
        report["roll_pitch_gyro"] = {"omega_r_limit_rad_s": limit, "Jr": scenario.vehicle.Jr,
                                     "note": "smallest |Omega_r| at which the coupled roll-pitch loop is unstable"}
    verified = None
    if getattr(args, "verify", False):
        if args.delay or args.at:
            raise ScenarioError("--verify measures the scenario's own loop at the start: not with --delay or --at "
                                "(put a delay in [actuators] delay_periods instead)")
        if scenario.mission is not None:
            raise ScenarioError("--verify measures the inner loops in hover: not with a [mission]")
        _say("measuring the margins by sine injection through the nonlinear loop ...")
        verified = {ch: analysis.verify_margins(scenario, ch) for ch in lps}
        report["verified"] = {"note": "(double integrator, engine linearisation, measured by sine injection)",
                              **verified}
    report["scenario"] = scenario.to_dict()
    with staged(args.out, args.force) as tmp:
        (tmp / "margins.json").write_text(json.dumps(report, indent=2))
        if not args.no_figures:
            from ..figures.plots_analysis import analysis_figures

            analysis_figures(scenario, lps, margins, tmp / "figures", limit, args.at, state)
    _say(f"wrote {args.out}/margins.json" + ("" if args.no_figures else ", figures/"))
    print(f"operating point: {state}")
    print(f"{'channel':<9} {'GM [dB]':>8} {'PM [deg]':>9} {'delay m. [ms]':>13} {'crossover':>10} "
          f"{'bandwidth':>10} {'max|S|':>7} {'noise gain':>11}")
    def f(v, scale=1.0, fmt="{:.2f}"):
        return _fmt(v, scale, fmt, none="inf")

    def delay_cell(m):
        # None is infinite only for a stable loop that never crosses |L| = 1; an unstable loop
        # has no delay margin at all.
        if not m["closed_loop_stable"]:
            return "unstable"
        return f(m["delay_margin_s"], 1e3, "{:.1f}")

    for ch, m in margins.items():
        print(f"{ch:<9} {f(m['gain_margin_db']):>8} {f(m['phase_margin_deg']):>9} "
              f"{delay_cell(m):>13} {f(m['crossover_rad_s']):>10} "
              f"{f(m['bandwidth_rad_s']):>10} {f(m['sensitivity_peak']):>7} {f(m['noise_gain'], 1, '{:.4g}'):>11}")
    if verified:
        print("margins predicted (double integrator / engine linearisation) and measured by sine injection:")
        print(f"{'channel':<9} {'PM [deg]':>26} {'GM [dB]':>26}")
        for ch, v in verified.items():
            cells = [" / ".join(f(x) for x in v[k]) if v[k] else "-" for k in ("phase_margin_deg", "gain_margin_db")]
            print(f"{ch:<9} {cells[0]:>26} {cells[1]:>26}")
    for ch, m in margins.items():
        if not m["closed_loop_stable"]:
            eng = m.get("engine_closed_loop_stable")
            print(f"{ch}: the loop analysed (the controller on the double integrator b_true / s^2) is unstable "
                  f"(closed-loop pole |z| = {m['closed_loop_pole_max']:.6f})"
                  + ("" if eng is None else
                     "; the controller closed around the engine's own equations linearised at this state "
                     f"(CoM coupling, drag) is {'stable' if eng else 'unstable too'} "
                     f"(|z| = {m['engine_closed_loop_pole_max']:.6f})"
                     + (": these margins are the double integrator's, not the vehicle's" if eng else "")))
    if limit is not None:
        print(f"roll-pitch loop unstable beyond |Omega_r| = {limit:.4g} rad/s (Jr = {scenario.vehicle.Jr:g})")
    return 0


def _margin_table(names, before, after=None, k=None) -> str:
    rows = sorted(range(len(names)), key=lambda i: -(after if after is not None else before)[i])
    if k:
        rows = rows[:k]
    head = f"{'requirement':<52} {'start':>10}" + (f" {'tuned':>10}" if after is not None else "")
    lines = [head]
    for i in rows:
        line = f"{names[i][:52]:<52} {before[i]:>10.4g}"
        if after is not None:
            line += f" {after[i]:>10.4g}"
        lines.append(line)
    return "\n".join(lines)


def cmd_assess(args) -> int:
    """``qmadrc assess``: evaluate a scenario's gains against requirements; writes no file.

    Prints the objective, the verdict, the largest constraint (<= 0 holds), each run that
    failed and the table of the constraints, largest first, to stdout.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``scenario`` (a TOML file or None: the paper's experiment), ``preset``, ``set`` (list
        of ``KEY=VALUE``, :func:`qmadrc.cli_shared.load_scenario`) and ``requirements`` (a
        requirements TOML file or a preset's name: ``paper``, ``strict``).

    Returns
    -------
    int
        0 if the design is feasible, 4 if not.

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        Bad input (the scenario, a ``--set``, the requirements); :func:`main` returns 2.
    KeyboardInterrupt
        Ctrl-C (SIGTERM: its subclass ``Terminated``); :func:`main` returns 130 (143).
    """
    from ..studies.requirements import Requirements
    from ..studies.tuning import evaluate_design

    scenario = _load(args.scenario, args.preset, args.set)
    req = Requirements.load(args.requirements)
    ev, names, fails = evaluate_design(scenario, req)
    state = "feasible" if ev.feasible else "INFEASIBLE"
    print(f"'{scenario.name}' against '{req.name}': objective {ev.objective:.5g}, {state}, "
          f"largest constraint {max(ev.constraints):.4g} (<= 0 holds)")
    for i, sample, msg in fails:
        where = f"robust sample {i} {sample}" if sample else "the run"
        print(f"  {where}: {msg.split(';')[0]} (its constraints count as 1000)")
    print(_margin_table(names, ev.constraints))
    return 0 if ev.feasible else 4


def _run_or_none(scenario):
    """The nominal run of a design for the figures; None (drawn as missing) if it diverges.

    With online metrics: the kernel variant the tuner's batches ran on (a plain scenario's
    plain loop with them), so a first tune compiles no other loop for its figures (about 2 s);
    the log is the same bit for bit."""
    try:
        return _run(scenario, online_metrics=True)[0]
    except SimulationDiverged as e:
        _say(f"note: the nominal run of '{scenario.name}' diverged ({e.state_name} at t = {e.time:.3g} s); "
             f"it is left out of the figure")
        return None


def cmd_tune(args) -> int:
    """``qmadrc tune``: tune the gains against requirements (:func:`qmadrc.tuning.tune`).

    ``--out`` gets ``tuned.toml`` (the best design, its first line the verdict), ``log.csv``
    (one row per iteration), ``report.json`` and ``figures/requirements.png``,
    ``figures/convergence.png``, all at once when done. Ctrl-C (or SIGTERM) once a design has
    been evaluated stops the search and writes the best design so far (``report.json``'s
    status ``"interrupted"``). The result and, for an
    infeasible design, the constraints still violated go to stdout.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``scenario`` (a TOML file or None: the paper's experiment), ``preset``, ``set`` (list
        of ``KEY=VALUE``, :func:`qmadrc.cli_shared.load_scenario`), ``requirements`` (a
        requirements TOML file or a preset's name), ``out``, ``force``, ``solver`` (``"slsqp"``,
        ``"nelder-mead"``, ``"de"``), ``variables`` (``"paper"``, ``"per_channel"``,
        ``"bandwidth"``), ``start`` (``"scenario"``, ``"generic"``), ``maxiter`` (int), ``threads``
        (int or None: numba's default), ``scheduler`` (None, ``"local"`` or a Dask address
        ``tcp://HOST:PORT``), ``workers`` (int or None: the LocalCluster's processes), ``seed``
        (int, differential evolution's) and ``quiet`` (no per-iteration progress).

    Returns
    -------
    int
        0 if the design written is feasible, 4 if not (interrupted or not).

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        Bad input (the scenario, a ``--set``, the requirements, ``--out``, the scheduler's
        address); :func:`main` returns 2, nothing is written.
    KeyboardInterrupt
        Ctrl-C (SIGTERM: its subclass ``Terminated``) before a design was evaluated or after
        the search (while writing, say); nothing is written; :func:`main` returns 130 (143).
    """
    import csv

    from ..figures import plots
    from ..studies.requirements import Requirements
    from ..studies.tuning import GENERIC_START, ProgressPrinter, takes_plain_loop, tune

    if args.scheduler is not None:  # a malformed address is refused before anything starts
        from ..studies.campaign.execute import check_scheduler

        check_scheduler(args.scheduler)
    if not args.scheduler:  # (a cluster's workers compile in their own processes)
        _start_precompiling()  # told the tuner kernel's loop once the scenario is read
    scenario = _load(args.scenario, args.preset, args.set)
    with warnings.catch_warnings():  # (the search warns of them once it begins)
        warnings.simplefilter("ignore", ScenarioWarning)
        cp = scenario.compile()  # its refusals before anything is said or started
    if _helper:
        from . import _precompile

        # a plain scenario's batches run on the plain loop (tuning.PLAIN_LOOP)
        _precompile.tell(_helper[0], "tune" if takes_plain_loop(cp.P, cp.C) else "all")
    req = Requirements.load(args.requirements)
    check_out(args.out, args.force)
    start = GENERIC_START if args.start == "generic" else None
    _say(f"tuning '{scenario.name}' against '{req.name}' ({args.solver}, variables {args.variables}"
         f"{', robust over %d samples' % req.robust['samples'] if req.robust else ''}); Ctrl-C stops and keeps "
         f"the best design so far ...")
    backend = None
    if args.scheduler:  # the batches on a Dask cluster (qmadrc.campaign.execute.TuneBackend)
        from ..studies.campaign.execute import TuneBackend

        backend = TuneBackend(args.scheduler, args.workers)
        _say(f"tuning batches on {args.scheduler} ({backend.workers} workers)")
    try:
        res = tune(scenario, req, variables=args.variables, start=start, solver=args.solver, maxiter=args.maxiter,
                   threads=args.threads, seed=args.seed, backend=backend,
                   callback=None if args.quiet else ProgressPrinter())
    finally:
        if backend is not None:
            backend.close()
    out = args.out
    status = ("interrupted" if res.interrupted else "feasible" if res.final.feasible else "infeasible")
    with staged(out, args.force) as tmp:
        tuned = res.scenario.updated({"name": f"{scenario.name}-tuned",
                                      "description": f"{scenario.description}; gains tuned against '{req.name}'"})
        header = {"feasible": "every requirement holds",
                  "infeasible": "INFEASIBLE: some requirements are still violated (report.json lists them)",
                  "interrupted": "INTERRUPTED: the best design found before the stop"
                                 + ("" if res.final.feasible else ", INFEASIBLE")}[status]
        (tmp / "tuned.toml").write_text(
            f"# qmadrc tune against '{req.name}' ({res.solver}): {header}; objective {res.final.objective:.6g}, "
            f"largest constraint {max(res.final.constraints):.4g}\n" + tuned.to_toml(), encoding="utf-8")
        with (tmp / "log.csv").open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["iteration", "evaluations", "objective", "max_constraint", "step",
                                              "best_objective", "time_s"])
            w.writeheader()
            w.writerows(res.history)
        def finite(v):  # JSON has no infinity: an unsimulatable design's objective is null
            return float(v) if math.isfinite(v) else None

        report = {
            "status": status, "feasible": bool(res.final.feasible),
            "requirements": req.name, "solver": res.solver, "variables": args.variables, "message": res.message,
            "interrupted": res.interrupted, "simulations": res.simulations, "designs": res.designs,
            "wall_time_s": res.wall_time,
            "start": {"objective": finite(res.start.objective), "max_constraint": float(max(res.start.constraints)),
                      "feasible": res.start.feasible},
            "final": {"objective": finite(res.final.objective), "max_constraint": float(max(res.final.constraints)),
                      "feasible": res.final.feasible},
            "margins": [{"requirement": n, "start": float(a), "final": float(b)}
                        for n, a, b in zip(res.names, res.start.constraints, res.final.constraints)],
            "gains": tuned.to_dict()["controller"],
        }
        (tmp / "report.json").write_text(json.dumps(report, indent=2))
        figs = tmp / "figures"
        figs.mkdir()
        before, after = (_run_or_none(s) for s in (res.start_scenario, res.scenario))
        with warnings.catch_warnings():  # a bound past the run's end was reported when the search began
            warnings.simplefilter("ignore", ScenarioWarning)
            segs = req.segments(res.start_scenario)
        plots.fig_requirements(before, after, segs, f"'{req.name}' requirements: start (grey) and tuned (blue)"
                               ).savefig(figs / "requirements.png", dpi=100)
        plots.fig_convergence(res.history, final=res.final, requirements=req).savefig(figs / "convergence.png",
                                                                                     dpi=110)
    state = "feasible" if res.final.feasible else "INFEASIBLE"
    print(f"{res.message}; {res.simulations} simulations in {res.wall_time:.1f} s")
    print(f"objective {res.start.objective:.5g} -> {res.final.objective:.5g}; largest constraint "
          f"{max(res.start.constraints):.4g} -> {max(res.final.constraints):.4g} ({state})")
    if not res.final.feasible:
        print("requirements still violated (largest first):")
        print(_margin_table(res.names, res.start.constraints, res.final.constraints, k=8))
    _say(f"wrote {out}/tuned.toml, log.csv, report.json, figures/" + ("" if res.final.feasible else
         " (the design is INFEASIBLE: exit code 4)"))
    return 0 if res.final.feasible else 4


def cmd_scenario(args) -> int:
    """``qmadrc scenario show`` (print a complete scenario as TOML) or ``scenario check FILE``.

    ``check`` loads and compiles the file (every refusal of the loop's set-up included) and
    prints that it is valid; neither writes a file.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``action`` (``"show"`` or ``"check"``), then ``preset`` (show: a preset's name)
        or ``file`` (check: the scenario TOML file).

    Returns
    -------
    int
        0.

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        The file (or ``--preset``) is not a valid scenario; :func:`main` returns 2.
    """
    if args.action == "show":
        print(show_toml(_load(None, args.preset)), end="")
    else:
        s = Scenario.load(args.file)
        s.compile()
        print(f"{args.file}: valid scenario '{s.name}'")
    return 0


def _add_set(parser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="change one scenario key (a TOML value; a bare word is a string), e.g. "
                             "--set controller.kind=pd; repeatable")


def build_parser() -> argparse.ArgumentParser:
    """The ``qmadrc`` command line's parser, every subcommand included.

    Each subcommand sets ``func`` to its command (``cmd_simulate`` ... and those of
    :mod:`qmadrc.cli_tools`, :mod:`qmadrc.cli_web`, :mod:`qmadrc.cli_campaign`), called with
    the parsed namespace.

    Returns
    -------
    argparse.ArgumentParser
        A new parser (``prog="qmadrc"``; ``--version``; a subcommand required).
    """
    p = argparse.ArgumentParser(prog="qmadrc", description="Quadrotor-manipulator simulation with ADRC.")
    p.add_argument("--version", action="version", version=f"qmadrc {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="run a scenario, write time series, metrics and figures")
    s.add_argument("scenario", nargs="?", help="scenario TOML file (default: the paper's experiment)")
    s.add_argument("--preset", choices=sorted(PRESETS), help="a built-in scenario instead of a file")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--no-figures", action="store_true", help="skip the figures")
    _add_set(s)
    s.add_argument("--force", action="store_true", help="replace --out even if it holds files qmadrc did not write")
    s.set_defaults(func=cmd_simulate)

    f = sub.add_parser("figures", help="reproduce the paper's figures (Figs. 2, 5-17)")
    f.add_argument("scenario", nargs="?", help="scenario TOML file (default: the paper's experiment)")
    f.add_argument("--preset", choices=sorted(PRESETS))
    _add_set(f)
    f.add_argument("--out", required=True, help="output directory")
    f.add_argument("--force", action="store_true", help="replace --out even if it holds files qmadrc did not write")
    f.set_defaults(func=cmd_figures)

    t = sub.add_parser("tune", help="tune the ADRC gains against requirements (response optimisation)")
    t.add_argument("scenario", nargs="?", help="scenario TOML file (default: the paper's experiment)")
    t.add_argument("--preset", choices=sorted(PRESETS))
    _add_set(t)
    t.add_argument("--requirements", required=True, help="requirements TOML file, or a preset: paper, strict")
    t.add_argument("--out", required=True, help="output directory")
    t.add_argument("--solver", choices=["slsqp", "nelder-mead", "de"], default="slsqp")
    t.add_argument("--variables", choices=["paper", "per_channel", "bandwidth"], default="paper",
                   help="paper: 3 shared ESO gains + kp/kd per channel (11)")
    t.add_argument("--start", choices=["scenario", "generic"], default="scenario",
                   help="start from the scenario's gains or from a generic guess")
    t.add_argument("--maxiter", type=int, default=60)
    t.add_argument("--threads", type=int, default=None, help="numba threads (default: all cores)")
    t.add_argument("--scheduler", metavar="ADDRESS|local",
                   help="run the batches on Dask: 'local' for a LocalCluster here, or tcp://HOST:PORT (dask extra)")
    t.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (with --scheduler local)")
    t.add_argument("--seed", type=int, default=0, help="seed of the differential evolution")
    t.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    t.add_argument("--force", action="store_true", help="replace --out even if it holds files qmadrc did not write")
    t.set_defaults(func=cmd_tune)

    a = sub.add_parser("assess", help="evaluate a scenario's gains against requirements")
    a.add_argument("scenario", nargs="?")
    a.add_argument("--preset", choices=sorted(PRESETS))
    _add_set(a)
    a.add_argument("--requirements", required=True)
    a.set_defaults(func=cmd_assess)

    an = sub.add_parser("analyze", help="frequency analysis of the loops: margins, Bode, Nyquist (python-control)")
    an.add_argument("scenario", nargs="?", help="scenario TOML file (default: the paper's experiment)")
    an.add_argument("--preset", choices=sorted(PRESETS))
    _add_set(an)
    an.add_argument("--out", required=True, help="output directory")
    an.add_argument("--delay", type=float, default=0.0, help="an extra input delay, s (whole control periods)")
    an.add_argument("--at", type=float, default=0.0, metavar="TIME",
                    help="analyse the vehicle, arm and payloads as they are at this time of the scenario, s "
                         "(0 <= TIME <= simulation.duration; default 0, the start)")
    an.add_argument("--verify", action="store_true",
                    help="measure each channel's margins by sine injection through the nonlinear loop (a few "
                         "seconds of simulation per channel) beside the predicted ones")
    an.add_argument("--no-figures", action="store_true")
    an.add_argument("--force", action="store_true")
    an.set_defaults(func=cmd_analyze)

    c = sub.add_parser("scenario", help="print the default scenario or check a file")
    csub = c.add_subparsers(dest="action", required=True)
    show = csub.add_parser("show", help="print a complete scenario as TOML")
    show.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    chk = csub.add_parser("check", help="validate a scenario file")
    chk.add_argument("file")
    c.set_defaults(func=cmd_scenario)
    from . import cli_tools

    cli_tools.register(sub)  # animate, compare
    from . import cli_web

    cli_web.register(sub)  # serve
    from . import cli_campaign

    cli_campaign.register(sub)  # campaign
    from . import cli_export

    cli_export.register(sub)  # export-c
    return p


def _on_sigterm(signum, frame):
    raise Terminated


def main(argv=None) -> int:
    """Parse ``argv``, run the command, and turn its outcome into the exit code.

    Each distinct warning is said once on stderr (``qmadrc: warning: ...``) and the scenario
    warnings are kept in ``args.warnings`` (simulate's metrics.json lists them); an error is
    said on stderr as ``qmadrc: error: ...``. SIGTERM is handled as Ctrl-C while it runs (in
    the main thread); the compiling process of a cold cache is stopped whatever happens.

    Parameters
    ----------
    argv : list of str or None, default None
        The arguments after the program's name; None: ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit code: 0 done; 2 bad input (``ScenarioError``, ``ParameterError``, a bad
        ``QMADRC_SPEEDUPS``); 3 a simulation diverged; 4 infeasible (``tune``, ``assess``); 130
        Ctrl-C; 143 SIGTERM.

    Raises
    ------
    SystemExit
        From argparse: a command line it cannot parse (status 2, usage on stderr), ``--help``
        or ``--version`` (status 0).
    """
    args = build_parser().parse_args(argv)
    args.warnings = []
    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None

    said = set()

    def warn(message, category, *rest, **kw):
        # Each distinct warning once per command: a campaign builds every member from its base, and
        # a base's warning would otherwise be said (and listed) once per member.
        if str(message) in said:
            return
        said.add(str(message))
        if issubclass(category, ScenarioWarning):
            args.warnings.append(str(message))
        _say(f"qmadrc: warning: {message}")

    try:
        from .. import speedups

        speedups.enabled()  # a bad QMADRC_SPEEDUPS is bad input, before anything starts
        with warnings.catch_warnings():
            warnings.simplefilter("always", ScenarioWarning)
            warnings.showwarning = warn
            return args.func(args)
    except (ScenarioError, ParameterError) as e:
        _say(f"qmadrc: error: {e}")
        return 2
    except SimulationDiverged as e:
        wrote = getattr(args, "diverged", None)
        _say(f"qmadrc: {e}; " + (f"the run up to it is in {wrote}; --out is left as it was" if wrote else
                                 "nothing was written"))
        return 3
    except Terminated:
        _say("qmadrc: terminated (SIGTERM); nothing was written")
        return 143
    except KeyboardInterrupt:
        _say("qmadrc: interrupted; nothing was written")
        return 130
    finally:
        _stop_precompiling()
        if in_main:
            signal.signal(signal.SIGTERM, old_term)


def console() -> int:
    """The ``qmadrc`` program (``python -m qmadrc``): :func:`main` in a process of its own."""
    rc = main()
    from .. import speedups

    try:
        on = speedups.enabled()
    except ParameterError:  # (reported by main already)
        on = False
    if on:
        # Exiting, the interpreter collects garbage over every object still alive (numba's and
        # matplotlib's: about 0.2 s of a 1 s command). Frozen, they are only freed.
        import gc

        gc.freeze()
    return rc


if __name__ == "__main__":
    sys.exit(console())
