"""The web application behind ``qmadrc serve``: one static page and a small JSON API.

Routes (all JSON bodies are at most ``max_body`` bytes; every ``/api`` route is rate limited
per client address):

- ``GET /``, ``GET /static/<name>``: the page, its scripts (``app.js``, and ``plot.js``, the
  page's own canvas plotter) and style sheet; nothing is fetched from elsewhere. Only these
  fixed names are served; no path from a request ever reaches the file system.
- ``GET /api/state``: the page's fields (key, label, group, value, slider range), the
  requirements' name, and the limits.
- ``POST /api/simulate`` ``{"fields": {dotted key: value}}``: the scenario with those changes,
  run; the four channels' state, estimate, reference, total disturbance and its estimate and
  input, decimated; the requirement bounds in the plots' units; each requirement's signed
  distance and pass/fail; the objective.
- ``POST /api/tune/start`` ``{"fields", "mode", "solver", "maxiter"}``, ``GET /api/tune/progress``,
  ``POST /api/tune/stop``: one tuning job at a time, in a background thread.
- ``POST /api/export/toml`` ``{"fields"}``: the scenario as TOML, which ``qmadrc simulate``
  reruns exactly.

Every value goes through :meth:`qmadrc.scenario.Scenario.updated`; a refusal is HTTP 422 with
``{"error": message, "key": the field's dotted key}``, never a traceback.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Route

from ...sim import engine
from ...studies import tuning
from ...blocks.channels import CHANNELS
from ...errors import ParameterError, ScenarioError, SimulationDiverged
from ...studies.requirements import Requirements
from ...sim.result import Result
from ...config.scenario import Scenario
from . import STATIC

# --- limits -----------------------------------------------------------------------------------

MAX_BODY = 64 * 1024  # bytes of a request body
RATE = 50.0  # sustained requests per second per client address, /api routes
BURST = 100  # requests a client may make at once before the rate applies
MAX_POINTS = 1000  # samples per curve sent to the browser
LOG_EVERY = 5  # control periods per row of the curves drawn (requirements are checked on every period)
MAX_PERIODS = 2_000_000  # control periods x substeps a page run may take (the base scenario's cost)
MAX_TUNE_ITER = 500
TUNE_THREADS = None  # numba threads of the tuner (None: all cores)


class WebError(Exception):
    """A refused request: HTTP ``status`` with ``{"error": message, "key": key}``.

    Parameters
    ----------
    status : int
        The HTTP status (422 for a value refused, 404, 409 ...).
    message : str
        What is wrong, shown on the page.
    key : str or None, default None
        The page's field (dotted key) the refusal is about, which the page highlights.
    """

    def __init__(self, status: int, message: str, key: str | None = None):
        super().__init__(message)
        self.status, self.message, self.key = status, message, key


# --- the fields of the page -------------------------------------------------------------------

_GAIN_RANGE = {"p1": (1.0, 3.0e3), "p2": (1.0, 3.0e6), "p3": (1.0, 1.0e9), "kp": (0.1, 1.0e4), "kd": (0.1, 500.0),
               "wo": (1.0, 1000.0), "wc": (0.3, 100.0)}
SWITCHES = ("drag", "ground_effect", "wind", "com_coupling", "ground_contact")


def fields_of(s: Scenario) -> list[dict]:
    """The page's inputs with their values in scenario ``s``: dotted key (as the page sends it),
    label, group, kind ('number' or 'bool'), mode ('gains', 'bandwidth' or None), slider range.

    Parameters
    ----------
    s : qmadrc.scenario.Scenario
        The scenario whose values fill the fields.

    Returns
    -------
    list of dict
        One per field: ``key``, ``label``, ``group``, ``kind``, ``value``, ``mode``; a number
        also ``min``, ``max``, ``log`` (a logarithmic slider) and ``unit``; a field the
        scenario file decides (derived by a geometry, given by a profile or a mission) has
        ``disabled``, the reason.
    """
    c = s.controller
    out = []

    def num(key, label, group, value, lo, hi, log=False, mode=None, unit=""):
        out.append({"key": key, "label": label, "group": group, "kind": "number", "value": float(value),
                    "min": lo, "max": hi, "log": log, "mode": mode, "unit": unit})

    p = c.eso_gains["roll"]
    for i, name in enumerate(("p1", "p2", "p3")):
        num(f"controller.eso_gains[{i}]", name, "observer (all channels)", p[i], *_GAIN_RANGE[name], log=True,
            mode="gains")
    pd = hasattr(c, "kp")  # a kind with kp and kd (controllers.base.GAIN_KEYS); off has none
    for ch in CHANNELS if pd else ():
        n = ch.name
        num(f"controller.kp.{n}", f"kp {n}", "controller", c.kp[n], *_GAIN_RANGE["kp"], log=True, mode="gains")
        num(f"controller.kd.{n}", f"kd {n}", "controller", c.kd[n], *_GAIN_RANGE["kd"], log=True, mode="gains")
    for ch in CHANNELS:
        n = ch.name
        num(f"controller.eso_bandwidth.{n}", f"wo {n}", "bandwidths", c.eso_gains[n][0] / 3.0, *_GAIN_RANGE["wo"],
            log=True, mode="bandwidth", unit="rad/s")
        if pd:
            num(f"controller.controller_bandwidth.{n}", f"wc {n}", "bandwidths", math.sqrt(c.kp[n]),
                *_GAIN_RANGE["wc"], log=True, mode="bandwidth", unit="rad/s")
    d = s.disturbances
    flat = {"drag": d.drag.enabled, "ground_effect": d.ground_effect.enabled, "wind": d.wind.enabled,
            "com_coupling": d.com_coupling, "ground_contact": d.ground_contact}
    for k in SWITCHES:
        out.append({"key": f"disturbances.{k}", "label": k.replace("_", " "), "group": "disturbances",
                    "kind": "bool", "value": bool(flat[k]), "mode": None})
    beta = d.wind.beta
    num("disturbances.wind_beta", "wind amplitude", "disturbances", max(beta, key=abs), 0.0, 5.0)
    v = s.vehicle
    num("vehicle.mass", "mass", "vehicle", v.mass, round(0.5 * v.mass, 3), round(2.0 * v.mass, 3), unit="kg")
    num("vehicle.z_G", "z_G", "vehicle", v.z_G, -0.2, 0.3, unit="m")
    if s.geometry is not None:  # derived from [vehicle.geometry] (Eqs. 5, 7-10): shown, not sent
        for f in out[-2:]:
            f["disabled"] = "given by [vehicle.geometry] in the scenario file"
    r = s.reference
    for key, lo, hi, unit in (("roll_deg", -30.0, 30.0, "deg"), ("pitch_deg", -30.0, 30.0, "deg"),
                              ("yaw_deg", -90.0, 90.0, "deg"), ("altitude", 0.0, 20.0, "m")):
        num(f"reference.{key}", key.replace("_deg", ""), "set-points", getattr(r, key), lo, hi, unit=unit)
        if s.mission is not None:
            out[-1]["disabled"] = "the scenario flies a [mission]: its plan gives the references"
        elif getattr(r, f"{key}_profile") is not None:
            out[-1]["disabled"] = f"the scenario follows reference.{key}_profile"
    return out


def _allowed_keys() -> set:
    return {f["key"] for f in fields_of(Scenario())} | {"controller.eso_gains"}


ALLOWED = _allowed_keys()


def _list_keys() -> set:
    """The allowed keys whose scenario value is a list (disturbances.wind_beta: a number or a
    list of 6): the page may send those as a JSON array."""
    d = Scenario().to_dict()
    out = {"controller.eso_gains"}
    for key in ALLOWED:
        v = d
        for part in key.split("."):
            v = v.get(part) if isinstance(v, dict) else None
        if isinstance(v, (list, tuple)):
            out.add(key)
    return out


LIST_KEYS = _list_keys()


def nest(flat: dict) -> dict:
    """The page's flat ``{dotted key: value}`` as a partial scenario (``controller.eso_gains[i]``
    collected into the list ``eso_gains``); a key the page may not set is refused.

    Parameters
    ----------
    flat : dict
        ``{dotted key: value}``, the keys among :data:`ALLOWED`.

    Returns
    -------
    dict
        A partial scenario ({section: {key: value}}) for :meth:`Scenario.updated
        <qmadrc.scenario.Scenario.updated>`.

    Raises
    ------
    WebError
        422 for a key the page may not set, a table or list where a single value belongs,
        p1, p2, p3 not given together, or gains and bandwidths given together.
    """
    if not isinstance(flat, dict):
        raise WebError(422, f"fields must be an object of dotted keys, got {type(flat).__name__}")
    out: dict = {}
    eso: dict = {}
    for key, value in flat.items():
        if not isinstance(key, str) or key not in ALLOWED:
            raise WebError(422, f"{str(key)[:80]!r} cannot be set from the page; it accepts "
                                f"{', '.join(sorted(ALLOWED))}", str(key)[:80])
        if isinstance(value, dict) or (isinstance(value, list) and key not in LIST_KEYS):
            raise WebError(422, f"{key} must be a single value", key)
        if key.startswith("controller.eso_gains["):
            eso[int(key[len("controller.eso_gains["):-1])] = value
            continue
        parts = key.split(".")
        d = out
        for part in parts[:-1]:
            d = d.setdefault(part, {})
        d[parts[-1]] = value
    if eso:
        if set(eso) != {0, 1, 2}:
            raise WebError(422, "controller.eso_gains needs p1, p2 and p3 together", "controller.eso_gains")
        out.setdefault("controller", {})["eso_gains"] = [eso[0], eso[1], eso[2]]
    c = out.get("controller", {})
    if ("eso_gains" in c and "eso_bandwidth" in c) or (("kp" in c or "kd" in c) and "controller_bandwidth" in c):
        raise WebError(422, "give gains or bandwidths, not both", "mode")
    return out


def _field_of_error(message: str, flat: dict) -> str | None:
    """The page's field that a ScenarioError message names (the longest key it contains)."""
    hits = [k for k in flat if isinstance(k, str) and k.split("[")[0] in message]
    if not hits:
        return None
    best = max(hits, key=lambda k: len(k.split("[")[0]))
    return best.split("[")[0] if "[" in best else best


# --- the model: scenario, requirements, runs ---------------------------------------------------


def _series_json(x: np.ndarray, scale: float = 1.0) -> str:
    """A JSON array of 5 significant digits (non-finite values as null)."""
    x = np.asarray(x, dtype=float) * scale
    if not np.all(np.isfinite(x)):
        return json.dumps([float(f"{v:.5g}") if math.isfinite(v) else None for v in x.tolist()])
    return ("[" + ",".join(["%.5g"] * len(x)) + "]") % tuple(x.tolist())


class Model:
    """The base scenario (with the requirements' ``[scenario]`` overlay applied, as the tuner sees
    it), the requirements, and runs of the base changed by the page's fields.

    Parameters
    ----------
    base : qmadrc.scenario.Scenario
        The scenario the page starts from.
    requirements : qmadrc.requirements.Requirements or None
        What each run is checked against and a tune optimises; None for none.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If the scenario does not compile, takes more than :data:`MAX_PERIODS` plant steps, or
        the requirements do not fit it.
    """

    def __init__(self, base: Scenario, requirements: Requirements | None):
        self.requirements = requirements
        self.base = base.updated(requirements.scenario_overlay) if requirements and requirements.scenario_overlay \
            else base
        cp = self.base.compile()
        if cp.n_steps * cp.n_sub > MAX_PERIODS:
            raise ScenarioError(f"the scenario runs {cp.n_steps * cp.n_sub} plant steps; the page re-simulates on "
                                f"every change, so it takes at most {MAX_PERIODS} (shorten simulation.duration)")
        if requirements is not None:
            requirements.segments(self.base)  # refuses requirements that do not fit the scenario, here
        # The fields the page greys out (the scenario file decides them): refused, not ignored.
        self.disabled = {f["key"]: f["disabled"] for f in fields_of(self.base) if f.get("disabled")}

    def scenario(self, flat: dict) -> Scenario:
        """The base with the page's fields applied.

        Parameters
        ----------
        flat : dict
            ``{dotted key: value}`` (:func:`nest`).

        Returns
        -------
        qmadrc.scenario.Scenario

        Raises
        ------
        WebError
            422 for a greyed-out field or a value the scenario layer refuses, with the field.
        """
        for key in flat if isinstance(flat, dict) else ():
            if key in self.disabled:
                raise WebError(422, f"{key} cannot be set here: {self.disabled[key]}", key)
        try:
            return self.base.updated(nest(flat))
        except (ScenarioError, ParameterError) as e:
            raise WebError(422, str(e), _field_of_error(str(e), flat)) from None

    def simulate(self, flat: dict) -> dict:
        """Run the base with the page's fields, logged on every control period.

        Parameters
        ----------
        flat : dict
            ``{dotted key: value}`` (:func:`nest`).

        Returns
        -------
        dict
            For a run that held: ``__raw__``, the JSON text of the curves (decimated to about
            :data:`MAX_POINTS` points) and requirement rows, then ``warnings``, ``server_ms``
            and ``run_ms``. For a run that diverged: ``ok`` False, ``diverged`` (the message),
            ``time`` (s), ``state``, ``requirements`` (every row failed) and ``server_ms``.

        Raises
        ------
        WebError
            422 for a change refused (:meth:`scenario`) or a scenario that does not compile.
        """
        t0 = time.perf_counter()
        s = self.scenario(flat)
        try:
            cp = s.compile()
        except (ScenarioError, ParameterError) as e:
            raise WebError(422, str(e), _field_of_error(str(e), flat)) from None
        # One run, logged on every period: the requirements are read on every sample, the curves
        # sent to the page every LOG_EVERY-th row (the same rows a decimated run would log).
        cp = replace(cp, log_every=1)
        try:
            full = engine.run(cp, s, online_metrics=True)
        except SimulationDiverged as e:
            return {"ok": False, "diverged": str(e).replace("; nothing was written", ""), "time": e.time,
                    "state": e.state_name, "requirements": self._requirements_failed(s, cp),
                    "server_ms": 1e3 * (time.perf_counter() - t0)}
        t_run = time.perf_counter()
        out = self._payload(s, full, cp)
        out["warnings"] = full.warnings
        out["server_ms"] = 1e3 * (time.perf_counter() - t0)
        out["run_ms"] = 1e3 * (t_run - t0)
        return out

    def _rows(self, n: int) -> np.ndarray:
        step = max(1, math.ceil(n / MAX_POINTS))
        idx = np.arange(0, n, step)
        return idx if idx[-1] == n - 1 else np.append(idx, n - 1)

    def _payload(self, s: Scenario, full, cp) -> dict:
        req = self._evaluate(s, full, cp)
        r = Result(full.data[::LOG_EVERY], full.columns)
        t = np.arange(len(r)) * (LOG_EVERY / s.controller.rate_hz)
        idx = self._rows(len(r))
        chans = {}
        parts = []
        for ch in CHANNELS:
            k = ch.display_scale
            u = ch.input_name
            series = {"state": (ch.symbol, k), "estimate": (f"{ch.symbol}_hat", k),
                      "reference": (f"{ch.symbol}_ref", k), "f_true": (f"f_{ch.symbol}_true", 1.0), "f_hat": (f"f_{ch.symbol}_hat", 1.0),
                      "input": (u, 1.0), "input_cmd": (f"{u}_cmd", 1.0)}
            meta = {"label": ch.noun, "unit": ch.display_unit, "input_name": u, "input_unit": ch.input_unit,
                    "disturbance_unit": ch.disturbance_unit.replace("$^2$", "²"), "symbol": ch.symbol,
                    "bounds": [b for b in req.get("bounds", []) if b["channel"] == ch.name]}
            chans[ch.name] = meta
            parts.append(f'"{ch.name}":{{' + ",".join(f'"{name}":{_series_json(r[col][idx], sc)}'
                                                       for name, (col, sc) in series.items()) + "}")
        c = s.controller
        meta = {"ok": True, "channels": chans, "requirements": {k: v for k, v in req.items() if k != "bounds"},
                "controller": {"eso_gains": {n: list(c.eso_gains[n]) for n in c.eso_gains},
                               **({"kp": dict(c.kp), "kd": dict(c.kd)} if hasattr(c, "kp") else {})}}
        # The curves are written as text (5 significant digits), the rest by json: one JSON object.
        return {"__raw__": '{"t":' + _series_json(t[idx]) + ',"series":{' + ",".join(parts) + "},"
                + json.dumps(meta)[1:-1]}

    def _evaluate(self, s: Scenario, fr, cp) -> dict:
        req = self.requirements
        if req is None:
            return {"name": None, "rows": [], "bounds": []}
        try:
            segs = req.segments(s)
        except ScenarioError as e:
            return {"name": req.name, "error": str(e), "rows": [], "bounds": []}
        # The tuner's numbers: every requirement on every control sample of the full log.
        sig = {n: fr[n][None, :] for n in req.signals_needed(segs)}
        obj, cons = req.evaluate(segs, fr.t, sig, fr.online_metrics[None])
        tol = tuning.FEASIBILITY_TOL
        # Each requirement is met within its own tolerance (its units, SDO's semantics).
        rows = [{"name": seg.name, "signal": seg.signal, "distance": _finite(d), "pass": bool(d <= seg.tol)}
                for seg, d in zip(segs, cons[0])]
        margin_rows = _margin_rows(req, s, cp)
        bounds = []
        for seg, row in zip(segs, rows):
            placed = _placement(seg.signal) if seg.time_bound else None
            if placed is None:
                continue
            channel, panel, k = placed
            v0, v1 = (seg.offset + seg.v0 * seg.scale) * k, (seg.offset + seg.v1 * seg.scale) * k
            bounds.append({"channel": channel, "panel": panel, "name": seg.name, "kind": seg.kind,
                           "t": [seg.t0, seg.t1], "v": [v0, v1], "abs": seg.use_abs, "pass": row["pass"]})
        rows += margin_rows
        feasible = all(x["pass"] for x in rows) and math.isfinite(float(obj[0]))
        return {"name": req.name, "description": req.description, "objective": _finite(obj[0]),
                "feasible": feasible, "rows": rows, "bounds": bounds, "robust": req.robust is not None,
                "tolerance": tol}

    def _requirements_failed(self, s: Scenario, cp) -> dict:
        req = self.requirements
        if req is None:
            return {"name": None, "rows": []}
        try:
            segs = req.segments(s)
        except ScenarioError as e:
            return {"name": req.name, "error": str(e), "rows": []}
        return {"name": req.name, "objective": None, "feasible": False, "robust": req.robust is not None,
                "rows": [{"name": seg.name, "signal": seg.signal, "distance": None, "pass": False} for seg in segs]
                + _margin_rows(req, s, cp)}

    def export_toml(self, flat: dict) -> str:
        """The base with the page's fields as complete TOML, which ``qmadrc simulate`` reruns.

        Parameters
        ----------
        flat : dict
            ``{dotted key: value}`` (:func:`nest`).

        Returns
        -------
        str

        Raises
        ------
        WebError
            422 for a change refused or a scenario that does not compile.
        """
        s = self.scenario(flat)
        try:
            s.compile()
        except (ScenarioError, ParameterError) as e:
            raise WebError(422, str(e), _field_of_error(str(e), flat)) from None
        return s.to_toml()


def _margin_rows(req: Requirements, s: Scenario, cp) -> list[dict]:
    """The ``[[margin]]`` requirements' rows: the tuner's constraints (``tuning.Problem._margins``),
    from ``analysis.design_margins`` of the design shown (no simulation)."""
    specs = getattr(req, "margins", None) or []
    if not specs:
        return []
    from ...studies import analysis

    tol = tuning.FEASIBILITY_TOL
    out = []
    for mg in specs:
        for name, d in zip(mg.names(), mg.constraints(analysis.design_margins(s, mg.channel, cp))):
            out.append({"name": name, "signal": None, "distance": _finite(d), "pass": bool(d <= tol)})
    return out


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _placement(signal: str):
    """(channel, panel, display scale) of the plot a bounded signal is drawn on, or None."""
    for ch in CHANNELS:
        if signal in (ch.symbol, f"{ch.symbol}_hat", f"{ch.symbol}_ref"):
            return ch.name, "state", ch.display_scale
        if signal in (f"f_{ch.symbol}_true", f"f_{ch.symbol}_hat"):
            return ch.name, "disturbance", 1.0
        if signal in (ch.input_name, f"{ch.input_name}_cmd"):
            return ch.name, "input", 1.0
    return None


# --- the tuning job ---------------------------------------------------------------------------


class TuneJob:
    """``tuning.tune`` in a background thread, with progress and a stop that keeps the best design.

    The tuner's ``callback`` (:class:`qmadrc.tuning.TuneProgress`, after each iteration and each
    batch of designs) records the iteration, the simulation count and the best design so far
    (as a [controller] overlay), and returns True once a stop is requested, which ``tune`` turns
    into "best design so far kept". A compiled batch is never interrupted: the stop takes effect
    when the running one returns (DE's population goes in small batches; docs/web.md has the
    times measured).

    Parameters
    ----------
    model : Model
        The page's model: its requirements are tuned against.
    flat : dict
        The page's fields, applied to the base for the start design.
    solver : str
        One of :data:`qmadrc.tuning.SOLVERS`.
    maxiter : int
        The solver's iteration limit.
    variables : str
        The design space: "paper" or "bandwidth" (:func:`qmadrc.tuning.tune`).

    Raises
    ------
    WebError
        422 if the fields are refused (:meth:`Model.scenario`).
    """

    def __init__(self, model: Model, flat: dict, solver: str, maxiter: int, variables: str):
        self.model = model
        self.base = model.scenario(flat)
        self.solver, self.maxiter, self.variables = solver, maxiter, variables
        self.state = "running"
        self.message = ""
        self.iteration = 0
        self.simulations = 0
        self.best = None  # {"controller": overlay, "objective", "max_constraint", "feasible"}
        self.best_version = 0
        self.history: list = []
        self.t0 = time.perf_counter()
        self.elapsed = 0.0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.thread = threading.Thread(target=self._work, name="qmadrc-web-tune", daemon=True)

    def start(self) -> None:
        """Start the tune in its background thread (once)."""
        if not tuning.kernels_loaded():
            # Loaded from numba's cache in a second or so, compiled in 10-20 s after an install or
            # an edit; neither can be interrupted, so a stop waits for it.
            self.message = ("compiling or loading the tuner's kernel (the first tune of this server; "
                            "a stop takes effect once it is ready)")
        self.thread.start()

    def stop(self) -> None:
        """Ask the tune to stop; it does when the running batch returns, keeping the best design."""
        self._stop.set()

    @property
    def running(self) -> bool:
        """Whether the job's thread is alive or its state is still "running"."""
        return self.thread.is_alive() or self.state == "running"

    def _progress(self, p: tuning.TuneProgress) -> bool:
        """The tuner's callback: record ``p``; True (stop) once the page asked for it."""
        with self._lock:
            # The solver's own count: 0 while the start design (and DE's first population) is
            # evaluated, then one per SLSQP / Nelder-Mead iteration or DE generation.
            self.iteration = p.iteration
            self.simulations = p.simulations
            if self.message.startswith("compiling"):
                self.message = ""
            if p.row is not None:
                row = p.row
                self.history.append({"iteration": row["iteration"], "objective": _finite(row["objective"]),
                                     "max_constraint": _finite(row["max_constraint"]),
                                     "best_objective": _finite(row["best_objective"])})
                del self.history[:-200]
            best = {"controller": _plain(p.controller), "objective": _finite(p.objective),
                    "max_constraint": _finite(p.max_constraint), "feasible": bool(p.feasible)}
            if self.best is None or best["controller"] != self.best["controller"]:
                self.best = best
                self.best_version += 1
        return self._stop.is_set()

    def _work(self) -> None:
        try:
            res = tuning.tune(self.base, self.model.requirements, variables=self.variables, solver=self.solver,
                              maxiter=self.maxiter, threads=TUNE_THREADS, callback=self._progress)
        except (ScenarioError, ParameterError, SimulationDiverged) as e:
            self._finish("failed", str(e))
            return
        except Exception as e:  # noqa: BLE001 - reported to the page, not as a traceback
            self._finish("failed", f"the tuner failed: {type(e).__name__}: {e}")
            return
        c = res.scenario.controller
        if self.variables == "bandwidth":
            overlay = {"eso_bandwidth": {n: c.eso_gains[n][0] / 3.0 for n in c.eso_gains},
                       "controller_bandwidth": {n: math.sqrt(c.kp[n]) for n in c.kp}}
        else:
            overlay = {"eso_gains": list(c.eso_gains["roll"]), "kp": dict(c.kp), "kd": dict(c.kd)}
        with self._lock:
            self.best = {"controller": _plain(overlay), "objective": _finite(res.final.objective),
                         "max_constraint": _finite(np.max(res.final.constraints)),
                         "feasible": bool(res.final.feasible)}
            self.best_version += 1
            self.simulations = res.simulations
        stopped = res.interrupted or self._stop.is_set()
        self._finish("stopped" if stopped else "done",
                     "stopped from the page: best design so far kept" if stopped else res.message)

    def _finish(self, state: str, message: str) -> None:
        with self._lock:
            self.state, self.message = state, message
            self.elapsed = time.perf_counter() - self.t0

    def progress(self) -> dict:
        """The job's state for ``GET /api/tune/progress``.

        Returns
        -------
        dict
            ``state`` ("running", "done", "stopped", "failed"), ``message``, ``iteration``,
            ``simulations``, ``solver``, ``variables``, ``elapsed_s``, ``best`` (the best design
            as a [controller] overlay, its objective, largest constraint and feasibility),
            ``best_version`` (incremented when ``best`` changes) and the last 50 rows of
            ``history``.
        """
        with self._lock:
            return {"state": self.state, "message": self.message, "iteration": self.iteration,
                    "simulations": self.simulations, "solver": self.solver, "variables": self.variables,
                    "elapsed_s": (time.perf_counter() - self.t0) if self.state == "running" else self.elapsed,
                    "best": self.best, "best_version": self.best_version, "history": self.history[-50:]}


def _plain(x):
    """Nested dicts/lists/tuples of numpy or Python numbers as JSON-ready Python values."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_plain(v) for v in x]
    return float(x)


# --- limits: request size, rate, security headers ------------------------------------------


class _Limits:
    """Pure ASGI middleware: a body larger than ``max_body`` is refused (413) whatever its
    Content-Length says, a client over its rate is refused (429), and every response carries a
    Content-Security-Policy that allows this origin only."""

    HEADERS = [(b"content-security-policy", b"default-src 'self'; script-src 'self'; style-src 'self' "
                b"'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self'; frame-ancestors 'none'; "
                b"base-uri 'none'; form-action 'none'"),
               (b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer"),
               (b"cache-control", b"no-store")]

    def __init__(self, app, max_body: int = MAX_BODY, rate: float = RATE, burst: int = BURST):
        self.app, self.max_body, self.rate, self.burst = app, max_body, rate, burst
        self.buckets: dict = {}
        self.lock = threading.Lock()

    def _allow(self, client: str) -> bool:
        now = time.monotonic()
        with self.lock:
            tokens, last = self.buckets.get(client, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - last) * self.rate)
            if len(self.buckets) > 10_000:
                self.buckets.clear()
            if tokens < 1.0:
                self.buckets[client] = (tokens, now)
                return False
            self.buckets[client] = (tokens - 1.0, now)
            return True

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_headers(message):
            if message["type"] == "http.response.start":
                message = {**message, "headers": list(message.get("headers", [])) + self.HEADERS}
            await send(message)

        if scope["path"].startswith("/api/"):
            client = (scope.get("client") or ("?", 0))[0]
            if not self._allow(client):
                return await _error(429, f"too many requests: at most {self.rate:g} per second "
                                         f"(bursts of {self.burst}); retry shortly",
                                    extra=[(b"retry-after", b"1")])(scope, receive, send_headers)
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body):
            return await _error(413, f"request body larger than {self.max_body} bytes")(scope, receive, send_headers)
        seen = 0

        async def counted():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_body:
                    raise WebError(413, f"request body larger than {self.max_body} bytes")
            return message

        return await self.app(scope, counted, send_headers)


def _error(status: int, message: str, key: str | None = None, extra=()) -> JSONResponse:
    r = JSONResponse({"error": message, "key": key}, status_code=status)
    for k, v in extra:
        r.headers[k.decode()] = v.decode()
    return r


_INT_DIGITS = 4300  # Python's int-from-string limit (sys.get_int_max_str_digits' default)


class _LongInt:
    """An integer of the request body too long to convert; ``digits`` counts them."""

    def __init__(self, digits: int):
        self.digits = digits


def _json_int(text: str):
    n = len(text.lstrip("-"))
    return _LongInt(n) if n > _INT_DIGITS else int(text)


def _too_long(v, path: str = ""):
    """(dotted path, digits) of the first too-long integer in the parsed body, or None."""
    if isinstance(v, _LongInt):
        return path, v.digits
    items = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list) else ()
    for k, x in items:
        if path == "fields" and isinstance(k, str):  # the page's keys are dotted already
            sub = k
        else:
            sub = f"{path}[{k}]" if isinstance(k, int) else (f"{path}.{k}" if path else str(k))
        found = _too_long(x, sub)
        if found is not None:
            return found
    return None


async def _json_body(request: Request, allowed=("fields",)) -> dict:
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
        raise WebError(415, "send the request body as application/json")
    body = await request.body()
    try:
        data = json.loads(body or b"{}", parse_int=_json_int)
    except (ValueError, RecursionError):
        raise WebError(400, "the request body is not valid JSON") from None
    where = _too_long(data)
    if where is not None:  # valid JSON, but Python converts no integer past 4300 digits
        path, n = where
        raise WebError(422, f"{path or 'the request body'}: an integer of {n} digits is beyond any allowed "
                            f"value (integers may have at most {_INT_DIGITS} digits)", path or None)
    if not isinstance(data, dict):
        raise WebError(422, "the request body must be a JSON object")
    for key in data:  # an option this route does not have is refused, not ignored
        if key not in allowed:
            raise WebError(422, f"{str(key)[:40]!r} is not an option of {request.url.path}; it takes "
                                f"{', '.join(allowed)}", str(key)[:40])
    return data


# The fields of the other mode, which the page hides: a tune in one mode refuses the other's.
_MODE_KEYS = {"gains": ("controller.eso_bandwidth.", "controller.controller_bandwidth."),
              "bandwidth": ("controller.eso_gains", "controller.kp.", "controller.kd.")}


# --- the application ----------------------------------------------------------------------------


def create_app(scenario: Scenario | None = None, requirements: Requirements | str | None = "paper", *,
               hosts=("127.0.0.1", "localhost", "testserver"), max_body: int = MAX_BODY, rate: float = RATE,
               burst: int = BURST, warm: bool = True) -> Starlette:
    """The web application for ``scenario`` (default: the paper's) against ``requirements`` (a
    :class:`Requirements`, a preset name or file, or None). ``hosts``: the Host headers accepted
    (guards against DNS rebinding). ``warm`` runs the scenario once (compiles the kernels).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario or None, default None
        The page's base scenario; None for the paper's experiment.
    requirements : Requirements, str, os.PathLike or None, default "paper"
        A :class:`~qmadrc.requirements.Requirements`, a preset name or a requirements file;
        None for no requirements (no checks, no tuning).
    hosts : sequence of str, default ("127.0.0.1", "localhost", "testserver")
        The Host headers accepted.
    max_body : int, default MAX_BODY
        The largest request body, bytes.
    rate : float, default RATE
        Sustained ``/api`` requests per second per client address.
    burst : int, default BURST
        Requests a client may make at once before ``rate`` applies.
    warm : bool, default True
        Run the scenario once before returning.

    Returns
    -------
    starlette.applications.Starlette
        With ``app.state.model`` (the :class:`Model`) and ``app.state.jobs``.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If the requirements cannot be read or the scenario is refused (:class:`Model`).
    """
    if isinstance(requirements, (str, Path)):
        requirements = Requirements.load(requirements)
    model = Model(scenario or Scenario(), requirements)
    if warm:
        model.simulate({})
    jobs = {"current": None}
    jobs_lock = threading.Lock()
    files = {"index.html": (STATIC / "index.html", "text/html; charset=utf-8"),
             "app.js": (STATIC / "app.js", "text/javascript; charset=utf-8"),
             "app.css": (STATIC / "app.css", "text/css; charset=utf-8"),
             "plot.js": (STATIC / "plot.js", "text/javascript; charset=utf-8")}

    def handled(fn):
        async def endpoint(request: Request):
            try:
                return await fn(request)
            except WebError as e:
                return _error(e.status, e.message, e.key)
            except Exception as e:  # noqa: BLE001 - a message, never a traceback
                return _error(500, f"internal error: {type(e).__name__}")
        return endpoint

    async def index(request):
        return FileResponse(files["index.html"][0], media_type=files["index.html"][1])

    async def static(request):
        name = request.path_params["name"]
        if name not in files:
            raise WebError(404, "not found")
        path, media = files[name]
        return FileResponse(path, media_type=media)

    async def state(request):
        req = model.requirements
        return JSONResponse({
            "scenario": {"name": model.base.name, "description": model.base.description},
            "requirements": None if req is None else {"name": req.name, "description": req.description,
                                                      "robust": req.robust is not None,
                                                      "overlay": req.scenario_overlay},
            "fields": fields_of(model.base), "solvers": list(tuning.SOLVERS),
            "limits": {"max_body": max_body, "rate": rate, "burst": burst, "max_tune_iter": MAX_TUNE_ITER}})

    async def simulate(request):
        data = await _json_body(request)
        out = await run_in_threadpool(model.simulate, data.get("fields", {}))
        if "__raw__" in out:
            raw = out.pop("__raw__")
            extra = json.dumps({k: v for k, v in out.items()})[1:-1]
            text = raw + ("," + extra if extra else "") + "}"
            return Response(text, media_type="application/json",
                            headers={"server-timing": f"sim;dur={out.get('server_ms', 0):.1f}"})
        return JSONResponse(out)

    async def tune_start(request):
        data = await _json_body(request, ("fields", "mode", "solver", "maxiter"))
        if model.requirements is None:
            raise WebError(409, "no requirements: start qmadrc serve with --requirements to tune")
        solver = data.get("solver", "slsqp")
        if solver not in tuning.SOLVERS:
            raise WebError(422, f"solver = {str(solver)[:40]!r}: must be one of {list(tuning.SOLVERS)}", "solver")
        maxiter = data.get("maxiter", 60)
        if isinstance(maxiter, bool) or not isinstance(maxiter, int) or not 1 <= maxiter <= MAX_TUNE_ITER:
            raise WebError(422, f"maxiter must be a whole number from 1 to {MAX_TUNE_ITER}", "maxiter")
        mode = data.get("mode", "gains")
        if mode not in ("gains", "bandwidth"):
            raise WebError(422, "mode must be 'gains' or 'bandwidth'", "mode")
        flat = data.get("fields", {})
        for key in flat if isinstance(flat, dict) else ():
            if isinstance(key, str) and key.startswith(_MODE_KEYS[mode]):
                other = "bandwidth" if mode == "gains" else "gains"
                raise WebError(422, f"{key} is a field of {other} mode; a tune in {mode} mode takes the "
                                    f"{mode} fields (set mode = {other!r} to tune the {other})", key)
        with jobs_lock:
            job = jobs["current"]
            if job is not None and job.running:
                raise WebError(409, "a tuning job is already running: stop it first (one job at a time)")
            job = TuneJob(model, flat, solver, maxiter, "bandwidth" if mode == "bandwidth" else "paper")
            jobs["current"] = job
            job.start()
        return JSONResponse(job.progress(), status_code=202)

    async def tune_progress(request):
        job = jobs["current"]
        return JSONResponse({"state": "idle"} if job is None else job.progress())

    async def tune_stop(request):
        job = jobs["current"]
        if job is None or not job.running:
            return JSONResponse({"state": "idle" if job is None else job.state})
        job.stop()
        return JSONResponse({"state": "stopping"})

    async def export_toml(request):
        data = await _json_body(request)
        text = await run_in_threadpool(model.export_toml, data.get("fields", {}))
        return Response(text, media_type="application/toml",
                        headers={"content-disposition": 'attachment; filename="scenario.toml"'})

    async def favicon(request):
        return Response(status_code=204)

    routes = [Route("/", handled(index)), Route("/static/{name}", handled(static)),
              Route("/favicon.ico", favicon),
              Route("/api/state", handled(state)),
              Route("/api/simulate", handled(simulate), methods=["POST"]),
              Route("/api/tune/start", handled(tune_start), methods=["POST"]),
              Route("/api/tune/progress", handled(tune_progress)),
              Route("/api/tune/stop", handled(tune_stop), methods=["POST"]),
              Route("/api/export/toml", handled(export_toml), methods=["POST"])]

    async def not_found(request, exc):
        code = getattr(exc, "status_code", 404)
        return _error(code, "method not allowed" if code == 405 else "not found")

    app = Starlette(routes=routes, middleware=[
        Middleware(_Limits, max_body=max_body, rate=rate, burst=burst),
        Middleware(TrustedHostMiddleware, allowed_hosts=list(hosts))],
        exception_handlers={404: not_found, 405: not_found})
    app.state.model = model
    app.state.jobs = jobs
    return app


__all__ = ["create_app", "Model", "TuneJob", "WebError", "fields_of", "nest", "MAX_BODY", "RATE", "BURST"]
