"""qmadrc serve (src/qmadrc/app/web): the JSON API through Starlette's TestClient, and the page in a
real headless browser (Debian's chromium driven by Selenium).

The API tests need the ``web`` extra; the browser test also needs selenium, ``/usr/bin/chromium``
(or ``chromium`` on PATH) and ``chromedriver`` (Debian: ``apt-get install chromium chromium-driver``).
Each skips with the reason when its part is missing.
"""

from __future__ import annotations

import base64
import json
import shutil
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("starlette", reason="the web extra is not installed (pip install '.[web]')")
try:  # Starlette's TestClient runs on httpx2 (or, deprecated, httpx)
    import httpx2  # noqa: F401
except ImportError:
    pytest.importorskip("httpx", reason="the web extra is not installed (pip install '.[web]'): httpx2")

from starlette.testclient import TestClient  # noqa: E402

from qmadrc import engine, tuning  # noqa: E402
from qmadrc.requirements import Requirements  # noqa: E402
from qmadrc.scenario import Scenario  # noqa: E402
from qmadrc.web import app as web  # noqa: E402

ALT_RISE = "step altitude: 80% rise by 4 s"


@pytest.fixture(scope="module")
def app():
    return web.create_app()


@pytest.fixture()
def client(app):
    app.state.jobs["current"] = None
    with TestClient(app) as c:
        yield c
    job = app.state.jobs["current"]
    if job is not None:
        job.stop()
        job.thread.join(30)


def sim(client, fields=None):
    r = client.post("/api/simulate", json={"fields": fields or {}})
    return r, (r.json() if r.headers.get("content-type", "").startswith("application/json") else None)


def rows(d):
    return {x["name"]: x for x in d["requirements"]["rows"]}


# --- the API ----------------------------------------------------------------------------------


def test_state_lists_the_fields_of_the_page(client):
    st = client.get("/api/state").json()
    keys = [f["key"] for f in st["fields"]]
    gains = [f for f in st["fields"] if f["mode"] == "gains"]
    assert len(gains) == 11  # p1, p2, p3 and kp, kd of four channels
    assert len([f for f in st["fields"] if f["mode"] == "bandwidth"]) == 8
    for k in ("disturbances.wind", "disturbances.ground_effect", "disturbances.drag", "disturbances.com_coupling",
              "disturbances.wind_beta", "vehicle.mass", "vehicle.z_G", "reference.altitude", "reference.roll_deg"):
        assert k in keys
    kp = {f["key"]: f["value"] for f in st["fields"]}
    assert kp["controller.kp.roll"] == Scenario().controller.kp["roll"]
    assert st["requirements"]["name"] == "paper"


def test_simulate_returns_four_channels_bounds_and_the_tuners_numbers(client):
    r, d = sim(client)
    assert r.status_code == 200 and d["ok"]
    n = len(d["t"])
    assert 500 <= n <= web.MAX_POINTS + 1 and d["t"][0] == 0.0
    for ch in ("roll", "pitch", "yaw", "altitude"):
        s = d["series"][ch]
        assert set(s) == {"state", "estimate", "reference", "f_true", "f_hat", "input", "input_cmd"}
        assert all(len(v) == n for v in s.values())
        assert any(b["panel"] == "state" for b in d["channels"][ch]["bounds"])
    assert abs(d["series"]["altitude"]["reference"][-1] - 5.0) < 1e-9
    assert abs(d["series"]["roll"]["reference"][-1] - 5.0) < 1e-6  # degrees on the page
    # The same objective and signed distances as the tuner (and qmadrc assess) compute.
    req = Requirements.load("paper")
    ev, names, _ = tuning.evaluate_design(Scenario(), req, "per_channel")
    assert d["requirements"]["objective"] == pytest.approx(ev.objective, rel=1e-9)
    got = rows(d)
    for name, c in zip(names, ev.constraints):
        if name in got:
            assert got[name]["distance"] == pytest.approx(float(c), abs=1e-9)
            assert got[name]["pass"] == (c <= tuning.FEASIBILITY_TOL)
    assert len(got) == len(req.segments(Scenario().updated(req.scenario_overlay)))


def test_margin_requirements_are_the_tuners_too():
    pytest.importorskip("control", reason="python-control is not installed")
    data = {"objective": {"disturbance_rmse": 1.0},
            "margin": [{"channel": "roll", "gain_margin_db": 6.0, "phase_margin_deg": 40.0},
                       {"channel": "altitude", "sensitivity_peak": 1.5}]}
    req = Requirements.from_dict(data)
    if not getattr(req, "margins", None):
        pytest.skip("this qmadrc's requirements have no [[margin]] tables")
    app = web.create_app(Scenario(), req, warm=False)
    with TestClient(app) as c:
        r, d = sim(c)
    assert r.status_code == 200
    ev, names, _ = tuning.evaluate_design(Scenario(), req, "per_channel")
    got = rows(d)
    margin_names = [n for n in names if n.startswith("margin ")]
    assert len(margin_names) == 3 and all(n in got for n in margin_names)
    for name, cval in zip(names, ev.constraints):
        if name in got:
            assert got[name]["distance"] == pytest.approx(float(cval), rel=1e-6, abs=1e-9)
    assert d["requirements"]["feasible"] == ev.feasible


def test_a_gain_change_redraws_and_flips_a_requirement(client):
    _, before = sim(client)
    _, after = sim(client, {"controller.kp.altitude": 0.2})
    assert rows(before)[ALT_RISE]["pass"] and not rows(after)[ALT_RISE]["pass"]
    assert before["series"]["altitude"]["state"] != after["series"]["altitude"]["state"]


def test_simulate_reports_its_server_time_within_the_round_trip(client):
    # The 100 ms of issue 14 is a benchmark row (benchmarks/web_latency.py), not a timed test.
    sim(client)
    for i in range(3):
        t0 = time.perf_counter()
        r, d = sim(client, {"controller.kp.roll": 80.0 + i, "vehicle.mass": 2.0 + 0.01 * i})
        trip = 1e3 * (time.perf_counter() - t0)
        assert r.status_code == 200
        assert 0.0 < d["run_ms"] <= d["server_ms"] <= trip


def test_bandwidth_mode_sets_the_gains_from_the_bandwidths(client):
    f = {f"controller.eso_bandwidth.{ch}": 40.0 for ch in ("roll", "pitch", "yaw", "altitude")}
    f |= {f"controller.controller_bandwidth.{ch}": 5.0 for ch in ("roll", "pitch", "yaw", "altitude")}
    r, d = sim(client, f)
    assert r.status_code == 200 and d["ok"]
    assert d["controller"]["eso_gains"]["yaw"] == pytest.approx([120.0, 4800.0, 64000.0])
    assert d["controller"]["kp"]["roll"] == pytest.approx(25.0) and d["controller"]["kd"]["roll"] == pytest.approx(10.0)


def test_switches_set_points_and_vehicle_reach_the_run(client):
    _, d0 = sim(client)
    _, d1 = sim(client, {"disturbances.wind": False, "disturbances.wind_beta": 0.0, "reference.altitude": 3.0,
                         "vehicle.mass": 2.3, "vehicle.z_G": 0.0, "reference.yaw_deg": -10.0})
    assert d1["series"]["altitude"]["reference"][-1] == pytest.approx(3.0)
    assert d1["series"]["yaw"]["reference"][-1] == pytest.approx(-10.0)
    assert d1["series"]["roll"]["f_true"] != d0["series"]["roll"]["f_true"]


@pytest.mark.parametrize("fields, key", [
    ({"vehicle.mass": -1}, "vehicle.mass"),
    ({"vehicle.mass": "heavy"}, "vehicle.mass"),
    ({"vehicle.z_G": float("nan")}, "vehicle.z_G"),
    ({"controller.kp.roll": 0}, "controller.kp.roll"),
    ({"controller.kd.yaw": True}, "controller.kd.yaw"),
    ({"controller.eso_gains[0]": 1, "controller.eso_gains[1]": 1, "controller.eso_gains[2]": 1e6},
     "controller.eso_gains"),
    ({"controller.eso_bandwidth.roll": 1e9}, "controller.eso_bandwidth.roll"),
    ({"disturbances.wind": "yes"}, "disturbances.wind"),
    ({"disturbances.wind_beta": 1e9}, "disturbances.wind_beta"),
    ({"reference.roll_deg": 120}, "reference.roll_deg"),
    ({"reference.altitude": [1, 2]}, "reference.altitude"),
    ({"simulation.duration": 1e6}, "simulation.duration"),
    ({"__class__": 1}, "__class__"),
    ({"controller.kp.roll": 50, "controller.controller_bandwidth.roll": 5}, "mode"),
    ({"controller.eso_gains[0]": 30}, "controller.eso_gains"),
])
def test_a_bad_value_is_a_422_naming_its_field(client, fields, key):
    r = client.post("/api/simulate", content=json.dumps({"fields": fields}, allow_nan=True),
                    headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    d = r.json()
    assert d["key"] == key and d["error"]
    assert "Traceback" not in r.text and 'File "' not in r.text
    r2 = client.post("/api/export/toml", content=json.dumps({"fields": fields}, allow_nan=True),
                     headers={"content-type": "application/json"})
    assert r2.status_code == 422 and r2.json()["key"] == key


def test_malformed_requests_are_refused_without_a_traceback(client):
    cases = [
        (client.post("/api/simulate", content=b"{not json", headers={"content-type": "application/json"}), 400),
        (client.post("/api/simulate", content=b"[1, 2]", headers={"content-type": "application/json"}), 422),
        (client.post("/api/simulate", content=b'{"fields": 5}', headers={"content-type": "application/json"}), 422),
        (client.post("/api/simulate", content=b"[" * 5000 + b"]" * 5000,
                     headers={"content-type": "application/json"}), 400),
        (client.post("/api/simulate", content=b"fields=1",
                     headers={"content-type": "application/x-www-form-urlencoded"}), 415),
        (client.get("/api/simulate"), 405),
        (client.get("/static/../app.py"), 404),
        (client.get("/static/%2e%2e%2fapp.py"), 404),
        (client.get("/etc/passwd"), 404),
        (client.get("/static/index.html?x=../../"), 200),
    ]
    for r, code in cases:
        assert r.status_code == code, (r.status_code, r.text[:200])
        assert "Traceback" not in r.text
        if code != 200:
            assert "error" in r.json()


def test_a_diverging_design_is_reported_not_raised(client):
    r, d = sim(client, {"controller.kd.roll": 0.1, "controller.kp.roll": 1e4})
    assert r.status_code == 200 and d["ok"] is False
    assert "diverged" in d["diverged"] and d["time"] > 0
    assert d["requirements"]["rows"] and not any(x["pass"] for x in d["requirements"]["rows"])


def test_request_size_is_limited(client):
    big = json.dumps({"fields": {"vehicle.mass": 2.0}, "pad": "x" * (web.MAX_BODY + 10)})
    r = client.post("/api/simulate", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "larger than" in r.json()["error"]

    def chunks():  # no Content-Length: counted as it arrives
        for _ in range(40):
            yield b" " * 4096
        yield b"{}"

    r = client.post("/api/simulate", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_requests_are_rate_limited_per_client():
    app = web.create_app(rate=2.0, burst=3, warm=False)
    with TestClient(app) as c:
        codes = [c.get("/api/tune/progress").status_code for _ in range(5)]
        assert codes[:3] == [200, 200, 200] and codes[3] == 429
        r = c.get("/api/tune/progress")
        assert r.status_code == 429 and r.headers["retry-after"] == "1" and "too many" in r.json()["error"]
        assert c.get("/").status_code == 200  # the page itself is not an /api route
        time.sleep(0.6)
        assert c.get("/api/tune/progress").status_code == 200


def test_security_headers_and_host_check(client):
    r = client.get("/")
    assert r.status_code == 200 and "/static/plot.js" in r.text and "/static/app.js" in r.text
    csp = r.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "script-src 'self'" in csp
    assert r.headers["x-content-type-options"] == "nosniff"
    js = client.get("/static/plot.js")
    assert js.status_code == 200 and b"QPlot" in js.content  # the page's own plotter, no CDN
    assert "https://" not in client.get("/").text and client.get("/static/plotly.min.js").status_code == 404
    assert client.get("/", headers={"host": "evil.example"}).status_code == 400  # DNS rebinding


def test_a_wildcard_address_keeps_the_host_check_with_allow_host(capsys):
    import argparse

    from qmadrc import cli_web
    from qmadrc.errors import ScenarioError

    p = argparse.ArgumentParser()
    cli_web.register(p.add_subparsers(dest="command"))
    a = p.parse_args(["serve", "--host", "0.0.0.0", "--allow-host", "Box.LAN", "--allow-host", "*.example.org",
                      "--allow-host", "fe80::1"])
    hosts = cli_web.served_hosts(a.host, a.allow_host)
    assert "*" not in hosts and "0.0.0.0" not in hosts
    app = web.create_app(requirements=None, warm=False, hosts=hosts)
    with TestClient(app) as c:
        for host, code in (("localhost:8050", 200), ("127.0.0.1", 200), ("[::1]:8050", 200), ("box.lan:8050", 200),
                           ("pc.example.org", 200), ("[fe80::1]:8050", 200), ("evil.example", 400),
                           ("192.168.1.5:8050", 400), ("example.org.evil.example", 400), ("", 400)):
            assert c.get("/api/tune/progress", headers={"host": host}).status_code == code, host
    # Without --allow-host only the loopback names (and a specific address listened on) pass.
    assert cli_web.served_hosts("0.0.0.0") == ["127.0.0.1", "localhost", "[::1]"]
    assert cli_web.served_hosts("::") == ["127.0.0.1", "localhost", "[::1]"]
    assert cli_web.served_hosts("192.168.1.5")[-1] == "192.168.1.5"
    for bad in ("*", "box.lan:8050", "http://box.lan", "a b", ""):
        with pytest.raises(ScenarioError, match="--allow-host"):
            cli_web.served_hosts("0.0.0.0", [bad])
    # The bad name is refused before anything is compiled or listened on.
    with pytest.raises(ScenarioError, match="'\\*' would accept any Host"):
        cli_web.cmd_serve(p.parse_args(["serve", "--host", "0.0.0.0", "--allow-host", "*", "--requirements", "none"]))


def test_concurrent_requests_get_their_own_answers(client):
    fields = [{"controller.kp.altitude": 5.0 + i, "vehicle.mass": 1.8 + 0.05 * i} for i in range(8)]
    alone = [sim(client, f)[1] for f in fields]
    with ThreadPoolExecutor(8) as ex:
        together = list(ex.map(lambda f: sim(client, f)[1], fields * 2))
    for i, d in enumerate(together):
        ref = alone[i % 8]
        assert d["series"] == ref["series"] and d["requirements"] == ref["requirements"]


def test_export_toml_is_the_scenario_simulate_reruns_exactly(client, tmp_path):
    from qmadrc import cli
    from qmadrc.result import Result

    fields = {"controller.kp.altitude": 7.5, "vehicle.mass": 2.2, "disturbances.drag": False,
              "reference.pitch_deg": -3.0}
    r = client.post("/api/export/toml", json={"fields": fields})
    assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    s = Scenario.from_toml(r.text)
    req = Requirements.load("paper")
    expect = Scenario().updated(req.scenario_overlay).updated(
        {"controller": {"kp": {"altitude": 7.5}}, "vehicle": {"mass": 2.2}, "disturbances": {"drag": False},
         "reference": {"pitch_deg": -3.0}})
    assert s == expect
    (tmp_path / "s.toml").write_text(r.text)
    assert cli.main(["simulate", str(tmp_path / "s.toml"), "--out", str(tmp_path / "run"), "--no-figures"]) == 0
    rerun = Result.read_csv(tmp_path / "run" / "timeseries.csv")
    direct = engine.run(expect.compile(), expect)
    assert np.array_equal(rerun.data, direct.data)
    # ... and the page's curves are that run's, every LOG_EVERY-th period, to 5 digits.
    _, d = sim(client, fields)
    page = np.array(d["series"]["altitude"]["state"])
    t = np.array(d["t"])
    k = np.rint(t * expect.controller.rate_hz).astype(int)
    assert np.allclose(page, direct["z"][k], rtol=5.1e-5, atol=1e-9)  # %.5g


def _wait(client, until, timeout=60.0):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        p = client.get("/api/tune/progress").json()
        if until(p):
            return p
        time.sleep(0.1)
    raise AssertionError(f"tuning progress did not get there in {timeout} s: {p}")


def test_one_tuning_job_at_a_time_progress_and_stop_keeps_the_best(client):
    start = {k: v for k, v in (("controller.eso_gains[0]", 30.0), ("controller.eso_gains[1]", 300.0),
                               ("controller.eso_gains[2]", 1000.0))}
    start |= {f"controller.{g}.{ch}": v for g, v in (("kp", 10.0), ("kd", 5.0))
              for ch in ("roll", "pitch", "yaw", "altitude")}
    r = client.post("/api/tune/start", json={"fields": start, "solver": "slsqp", "maxiter": 200})
    assert r.status_code == 202 and r.json()["state"] == "running"
    r2 = client.post("/api/tune/start", json={"fields": start})
    assert r2.status_code == 409 and "one job at a time" in r2.json()["error"]
    p = _wait(client, lambda p: p["iteration"] >= 3 and p["best"] is not None)
    assert p["state"] == "running" and p["simulations"] > 0 and p["history"]
    # The page stays answerable while the tuner runs.
    assert sim(client, start)[0].status_code == 200
    assert client.post("/api/tune/stop").json()["state"] == "stopping"
    p = _wait(client, lambda p: p["state"] != "running", timeout=30)
    assert p["state"] == "stopped" and p["message"] == "stopped from the page: best design so far kept"
    best = p["best"]
    # The best design, drawn: the page's simulate of its gains gives the tuner's objective.
    c = best["controller"]
    f = {f"controller.eso_gains[{i}]": v for i, v in enumerate(c["eso_gains"])}
    f |= {f"controller.{g}.{ch}": v for g in ("kp", "kd") for ch, v in c[g].items()}
    _, d = sim(client, f)
    assert d["requirements"]["objective"] == pytest.approx(best["objective"], rel=1e-9)
    # A new job may start once the last one ended.
    r3 = client.post("/api/tune/start", json={"fields": {}, "maxiter": 1, "solver": "nelder-mead"})
    assert r3.status_code == 202
    p = _wait(client, lambda p: p["state"] != "running")
    assert p["state"] == "done" and p["best"] is not None


def test_a_de_tune_counts_its_population_and_stops_within_a_fraction_of_a_second():
    # The strict set's 6 robust samples make DE's first population 88 x 6 simulations: one batch
    # of it took about 5 s here (up to 25 s on a loaded machine), and a stop waited for it.
    app = web.create_app(requirements="strict")
    with TestClient(app) as c:
        r = c.post("/api/tune/start", json={"fields": {}, "solver": "de", "maxiter": 200})
        assert r.status_code == 202
        # Within the first population (iteration 0), the simulations already count up.
        p = _wait(c, lambda p: p["iteration"] == 0 and p["simulations"] > 6 and p["history"], timeout=120)
        assert p["state"] == "running" and not p["message"]
        t0 = time.perf_counter()
        assert c.post("/api/tune/stop").json()["state"] == "stopping"
        job = app.state.jobs["current"]
        job.thread.join(30)
        took = time.perf_counter() - t0
        p = c.get("/api/tune/progress").json()
    assert took < 1.0, f"the stop took {took:.2f} s"
    assert p["state"] == "stopped" and p["best"] is not None
    # The solver's own iteration (0: the start design and the first population), not rows counted.
    assert p["iteration"] == p["history"][-1]["iteration"] == 0


def test_the_page_stops_a_tune_through_its_callback_without_tracing_the_thread(client, monkeypatch):
    import sys

    traced = []
    real_settrace = sys.settrace
    monkeypatch.setattr(sys, "settrace", lambda f: (traced.append(f), real_settrace(f))[1])
    answers = []
    real_tune = tuning.tune

    def watched(*args, callback=None, **kw):
        assert callable(callback)

        def cb(p):
            answers.append(bool(callback(p)))
            return answers[-1]

        res = real_tune(*args, callback=cb, **kw)
        answers.append(res)
        return res

    monkeypatch.setattr(tuning, "tune", watched)
    r = client.post("/api/tune/start", json={"fields": {}, "solver": "nelder-mead", "maxiter": 500})
    assert r.status_code == 202
    _wait(client, lambda p: p["iteration"] >= 2 and p["best"] is not None)
    t0 = time.perf_counter()
    client.post("/api/tune/stop")
    p = _wait(client, lambda p: p["state"] != "running", timeout=30)
    took = time.perf_counter() - t0
    assert p["state"] == "stopped" and p["message"] == "stopped from the page: best design so far kept"
    # The callback said stop once, was not called again, and tune kept the best design so far.
    res = answers[-1]
    assert answers[-2] is True and answers[:-2] and not any(answers[:-2])
    assert res.interrupted and res.message.startswith("stopped by the callback")
    assert p["best"]["objective"] == pytest.approx(res.final.objective, rel=1e-12)
    assert p["iteration"] == p["history"][-1]["iteration"] == len(res.history) - 1
    assert took < 5.0, f"the stop took {took:.2f} s"
    assert not traced


def test_the_web_package_does_not_trace_frames():
    # The page reads the tuner through tune's callback, not through another thread's frames.
    import qmadrc.web

    root = Path(qmadrc.web.__file__).parent
    files = sorted(root.rglob("*.py"))
    assert files
    for f in files:
        text = f.read_text(encoding="utf-8")
        for word in ("settrace", "gettrace", "f_locals", "f_trace", "sys._getframe"):
            assert word not in text, f"{f.name} uses {word}"


def test_the_api_refuses_fields_the_page_greys_out_and_options_it_does_not_have(client):
    from qmadrc.scenario import PRESETS

    # Fields of the other mode, in a tune of one mode.
    for mode, key in (("bandwidth", "controller.kd.roll"), ("bandwidth", "controller.eso_gains[0]"),
                      ("gains", "controller.eso_bandwidth.yaw")):
        r = client.post("/api/tune/start", json={"fields": {key: 5.0}, "mode": mode, "solver": "de", "maxiter": 2})
        assert r.status_code == 422 and r.json()["key"] == key and "mode" in r.json()["error"], r.text
    # Options no route has (the page cannot set a DE population, for one).
    for path, body, key in (("/api/tune/start", {"solver": "de", "popsize": 30}, "popsize"),
                            ("/api/simulate", {"fields": {}, "mode": "bandwidth"}, "mode"),
                            ("/api/export/toml", {"fields": {}, "duration": 3}, "duration")):
        r = client.post(path, json=body)
        assert r.status_code == 422 and r.json()["key"] == key, (path, r.text)
    assert client.get("/api/tune/progress").json()["state"] == "idle"
    # Set-points a [mission] or a profile gives: greyed out on the page, refused by every route.
    for s, key in ((PRESETS["mission_square"](), "reference.altitude"),
                   (Scenario().updated({"reference": {"altitude_profile": [[0.0, 0.0], [5.0, 2.0]]}}),
                    "reference.altitude")):
        app = web.create_app(s, None, warm=False)
        with TestClient(app) as c:
            assert any(f["key"] == key and f.get("disabled") for f in c.get("/api/state").json()["fields"])
            for path in ("/api/simulate", "/api/export/toml"):
                r = c.post(path, json={"fields": {key: 3.0}})
                assert r.status_code == 422 and r.json()["key"] == key and "cannot be set" in r.json()["error"]


def test_tune_start_refuses_bad_options(client):
    for body, key in (({"solver": "magic"}, "solver"), ({"maxiter": 0}, "maxiter"), ({"maxiter": 1e9}, "maxiter"),
                      ({"maxiter": "5"}, "maxiter"), ({"mode": "x"}, "mode"),
                      ({"fields": {"vehicle.mass": -2}}, "vehicle.mass")):
        r = client.post("/api/tune/start", json=body)
        assert r.status_code == 422 and r.json()["key"] == key, (body, r.text)
    assert client.get("/api/tune/progress").json()["state"] == "idle"


def test_without_requirements_the_page_simulates_and_refuses_to_tune():
    app = web.create_app(requirements=None, warm=False)
    with TestClient(app) as c:
        r, d = sim(c)
        assert r.status_code == 200 and d["requirements"]["rows"] == []
        assert c.post("/api/tune/start", json={}).status_code == 409


@pytest.mark.parametrize("name", ["paper", "fig5", "pick_and_place", "mission_square", "geometry"])
def test_the_pages_own_fields_simulate_for_every_preset(name):
    from qmadrc.scenario import PRESETS

    s = PRESETS[name]() if name != "geometry" else Scenario().updated({"vehicle": {"geometry": {"d1": 0.5}}})
    req = None if name == "pick_and_place" else "paper"  # its altitude starts and ends at 0: no step
    app = web.create_app(s, req, warm=False)
    with TestClient(app) as c:
        fields = c.get("/api/state").json()["fields"]
        sent = {f["key"]: f["value"] for f in fields if f["mode"] in (None, "gains") and not f.get("disabled")}
        r, d = sim(c, sent)
        assert r.status_code == 200, r.text
        off = {f["key"] for f in fields if f.get("disabled")}
        if name == "mission_square":
            assert {k for k in off if k.startswith("reference.")} == {
                "reference.roll_deg", "reference.pitch_deg", "reference.yaw_deg", "reference.altitude"}
        if name == "paper":
            assert not off
        if name == "geometry":
            assert {f["key"] for f in fields if f.get("disabled")} == {"vehicle.mass", "vehicle.z_G"}
            r, d = sim(c, {"vehicle.mass": 2.0})
            assert r.status_code == 422 and d["key"] == "vehicle.mass" and "geometry" in d["error"]


def test_serve_subcommand_parses_and_refuses_a_busy_port():
    import argparse

    from qmadrc import cli_web
    from qmadrc.errors import ScenarioError

    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    cli_web.register(sub)
    cli_web.register(sub)  # once only
    a = p.parse_args(["serve"])
    assert (a.host, a.port, a.requirements) == ("127.0.0.1", 8050, "paper")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        a = p.parse_args(["serve", "--port", str(s.getsockname()[1]), "--requirements", "none"])
        with pytest.raises(ScenarioError, match="cannot listen"):
            cli_web.cmd_serve(a)


# --- the page in a real browser ----------------------------------------------------------------


def _chromium():
    for path in ("/usr/bin/chromium", shutil.which("chromium") or "", shutil.which("chromium-browser") or ""):
        if path and shutil.which(path):
            return path
    return None


@pytest.fixture()
def browser():
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")
    binary = _chromium()
    if binary is None:
        pytest.skip("no chromium browser (Debian: apt-get install chromium)")
    driver_path = shutil.which("chromedriver")
    if driver_path is None:
        pytest.skip("no chromedriver (Debian: apt-get install chromium-driver); selenium would download one")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu", "--window-size=1600,1300"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    from selenium.webdriver.chrome.service import Service

    try:
        drv = webdriver.Chrome(options=opts, service=Service(executable_path=driver_path))
    except Exception as e:  # noqa: BLE001 - a browser that cannot start is a skip, with the reason
        pytest.skip(f"chromium did not start under chromedriver: {type(e).__name__}: {str(e)[:200]}")
    yield drv
    drv.quit()


@pytest.fixture()
def server(app):
    uvicorn = pytest.importorskip("uvicorn", reason="the web extra is not installed (pip install '.[web]'): uvicorn")
    app.state.jobs["current"] = None
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    srv = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False))
    th = threading.Thread(target=srv.run, kwargs={"sockets": [sock]}, daemon=True)
    th.start()
    t0 = time.perf_counter()
    while not srv.started and time.perf_counter() - t0 < 20:
        time.sleep(0.02)
    assert srv.started
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    th.join(10)
    sock.close()


def _settled(drv, renders_above, timeout=20.0):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        st = drv.execute_script("const S = window.qmadrc; return S ? [S.renders, S.inflight, S.pending] : null;")
        if st and st[0] > renders_above and not st[1] and not st[2]:
            return st[0]
        time.sleep(0.05)
    raise AssertionError(f"the page did not redraw within {timeout} s: {st}")


def _verdicts(drv) -> dict:
    return drv.execute_script(
        "const o = {}; for (const tr of document.querySelectorAll('#req-table tbody tr')) "
        "o[tr.dataset.name] = tr.classList.contains('pass'); return o;")


def _curve(drv, channel="altitude"):
    return drv.execute_script(f"return Array.from(document.getElementById('plot-{channel}').data[0].y);")


@pytest.mark.slow
def test_the_page_redraws_when_a_gain_moves_and_a_requirement_flips(browser, server, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    drv = browser
    drv.get(server + "/")
    n = _settled(drv, 0, timeout=30)
    assert n >= 4  # four channel figures drawn
    before = _verdicts(drv)
    assert before[ALT_RISE] is True
    curve0 = _curve(drv)
    drv.save_screenshot(str(tmp_path / "1_loaded.png"))

    # Move the altitude kp slider to its lowest value: the climb is too slow for the rise bound.
    slider = drv.find_element(By.ID, "f-controller_kp_altitude-slider")
    slider.send_keys(Keys.HOME)
    n = _settled(drv, n)
    after = _verdicts(drv)
    assert after[ALT_RISE] is False
    assert _curve(drv) != curve0
    num = drv.find_element(By.ID, "f-controller_kp_altitude")
    assert float(num.get_attribute("value")) == pytest.approx(0.1)
    assert "FAIL" in drv.find_element(By.CSS_SELECTOR, f'#req-table tr[data-name="{ALT_RISE}"]').text
    drv.save_screenshot(str(tmp_path / "2_gain_moved.png"))

    # Typing the gain back restores the design and the verdict.
    num.clear()
    num.send_keys("10.5246")
    n = _settled(drv, n)
    assert _verdicts(drv)[ALT_RISE] is True
    assert _curve(drv) == pytest.approx(curve0)

    # A bad value is shown next to its field, and nothing is redrawn.
    mass = drv.find_element(By.ID, "f-vehicle_mass")
    mass.clear()
    mass.send_keys("-3")
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 10:
        msg = drv.execute_script(
            "return document.querySelector('.field[data-key=\"vehicle.mass\"] .err').textContent;")
        if msg:
            break
        time.sleep(0.05)
    assert "vehicle.mass" in msg and "not allowed" in msg
    assert "invalid" in drv.find_element(By.CSS_SELECTOR, '.field[data-key="vehicle.mass"]').get_attribute("class")
    drv.save_screenshot(str(tmp_path / "3_bad_value.png"))
    mass.clear()
    mass.send_keys("2")
    n = _settled(drv, n)
    assert drv.execute_script("return document.querySelectorAll('.field.invalid').length;") == 0

    # Bandwidth mode: its fields replace the gains, carrying the design over (wo = p1 / 3, wc = sqrt(kp)).
    # Table 2's p1 as a bandwidth (all three observer poles at -9.9 rad/s) is too slow an observer:
    # the run diverges, and the page says so instead of drawing.
    drv.find_element(By.CSS_SELECTOR, 'input[name="mode"][value="bandwidth"]').click()
    wo = drv.find_element(By.ID, "f-controller_eso_bandwidth_altitude")
    assert wo.is_displayed() and not drv.find_element(By.ID, "f-controller_kp_altitude").is_displayed()
    assert float(wo.get_attribute("value")) == pytest.approx(Scenario().controller.eso_gains["altitude"][0] / 3)
    t0 = time.perf_counter()
    while "diverged" not in drv.find_element(By.ID, "status").text and time.perf_counter() - t0 < 10:
        time.sleep(0.05)
    assert "diverged" in drv.find_element(By.ID, "status").text
    for ch in ("roll", "pitch", "yaw", "altitude"):
        f = drv.find_element(By.ID, f"f-controller_eso_bandwidth_{ch}")
        f.clear()
        f.send_keys("60")
    n = _settled(drv, n)
    assert drv.execute_script("return window.qmadrc.last.controller.eso_gains.altitude;") == pytest.approx(
        [180.0, 10800.0, 216000.0])
    drv.find_element(By.CSS_SELECTOR, 'input[name="mode"][value="gains"]').click()
    n = _settled(drv, n)
    assert float(drv.find_element(By.ID, "f-controller_eso_gains_1_").get_attribute("value")) == pytest.approx(10800.0)

    # The latencies the page measures and shows: the server's answer within the round trip, the
    # drawing within the total, the painted frame after it. Their sizes (issue 14: within 100 ms)
    # are benchmark rows (benchmarks/web_latency.py), not asserted on a shared CI machine.
    lat = drv.execute_script("return window.qmadrc.latency;")
    assert len(lat) >= 4, lat
    for x in lat:
        assert 0.0 < x["server"] <= x["roundtrip"] + 1.0 and 0.0 <= x["draw"] <= x["total"], x
        assert x["roundtrip"] <= x["total"] + 1.0, x
        if "painted" in x:
            assert x["painted"] >= x["total"], x
    assert sum("painted" in x for x in lat) >= len(lat) - 1, lat

    # Figures export: the page draws a PNG offscreen (no server round trip, no file access).
    url = drv.execute_script("return window.qmadrc.toImage('altitude', 900, 700);")
    assert url.startswith("data:image/png;base64,"), url[:80]
    png = base64.b64decode(url.split(",", 1)[1])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "altitude_export.png").write_bytes(png)
    for shot in ("1_loaded.png", "2_gain_moved.png", "3_bad_value.png"):
        assert (tmp_path / shot).stat().st_size > 10_000

    # No script errors, no Content-Security-Policy refusals (the 422s of the bad value are expected).
    severe = [e for e in drv.get_log("browser") if e["level"] == "SEVERE" and "status of 422" not in e["message"]]
    assert not severe, severe


@pytest.mark.slow
def test_the_tune_button_draws_the_best_design_and_stop_keeps_it(browser, server, tmp_path):
    from selenium.webdriver.common.by import By

    drv = browser
    drv.get(server + "/")
    _settled(drv, 0, timeout=30)
    kp0 = drv.find_element(By.ID, "f-controller_kp_roll").get_attribute("value")
    drv.find_element(By.ID, "tune-start").click()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 60:
        if drv.execute_script("return window.qmadrc.bestVersion;") >= 2:
            break
        time.sleep(0.1)
    assert drv.execute_script("return window.qmadrc.bestVersion;") >= 2
    drv.find_element(By.ID, "tune-stop").click()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 30:
        text = drv.find_element(By.ID, "tune-progress").text
        if not text.startswith("running") and drv.find_element(By.ID, "tune-start").is_enabled():
            break
        time.sleep(0.1)
    assert text.startswith(("stopped", "done")), text
    _settled(drv, 0)
    kp1 = drv.find_element(By.ID, "f-controller_kp_roll").get_attribute("value")
    assert kp1 != kp0  # the fields hold the best design ...
    drv.save_screenshot(str(tmp_path / "4_tuned.png"))
    best = drv.execute_script("return fetch('/api/tune/progress').then(r => r.json());")["best"]
    page_obj = drv.execute_script("return window.qmadrc.last.requirements.objective;")
    assert page_obj == pytest.approx(best["objective"], rel=1e-9)  # ... and its run is drawn


def test_a_run_beyond_the_models_validity_angle_is_flagged_in_the_answer(client):
    r, d = sim(client, {"reference.roll_deg": 25.0})
    assert r.status_code == 200 and d["ok"]
    assert any("simulation.validity_angle_deg" in w for w in d["warnings"])
    r, d = sim(client, {})
    assert d["warnings"] == []


def test_wind_beta_takes_what_its_message_says_and_a_long_integer_is_named(client):
    # "must be a number or a list of 6 numbers": a list of 6 is taken (as a TOML file takes it),
    # a list of 5 gets that message, a dict is still not a value.
    r, d = sim(client, {"disturbances.wind_beta": [0.0, 0.0, 0.0, 0.1, 0.0, 0.0]})
    assert r.status_code == 200, r.text
    r, d = sim(client, {"disturbances.wind_beta": [1, 2, 3, 4, 5]})
    assert r.status_code == 422 and d["key"] == "disturbances.wind_beta" and "list of 6" in d["error"]
    r, d = sim(client, {"disturbances.wind_beta": "abc"})
    assert r.status_code == 422 and "list of 6" in d["error"]
    r, d = sim(client, {"disturbances.wind_beta": {"a": 1}})
    assert r.status_code == 422 and "single value" in d["error"]
    # 5000 digits is valid JSON, past Python's 4300-digit conversion limit: said so, by field.
    body = '{"fields": {"vehicle.mass": ' + "9" * 5000 + "}}"
    r = client.post("/api/simulate", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    d = r.json()
    assert d["key"] == "vehicle.mass" and "5000 digits" in d["error"] and "not valid JSON" not in d["error"]
    r = client.post("/api/simulate", content='{"fields": {"vehicle.mass": 2' + "0" * 4299 + "}}",
                    headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["key"] == "vehicle.mass"  # 4300 digits: converted, then out of range


def test_serve_on_a_wildcard_prints_urls_it_accepts_and_the_accepted_names(capsys, monkeypatch):
    # 0.0.0.0 is no Host a browser can send that the check accepts: the printed URL must be one
    # it does accept (localhost), followed by the --allow-host names, and the names listed.
    import argparse
    import re
    import socket

    import uvicorn

    from qmadrc import cli_web

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(uvicorn.Server, "run", lambda self: None)
    p = argparse.ArgumentParser()
    cli_web.register(p.add_subparsers(dest="command"))
    args = p.parse_args(["serve", "--host", "0.0.0.0", "--port", str(port), "--allow-host", "box.lan",
                         "--allow-host", "*.example.org", "--requirements", "none"])
    assert cli_web.cmd_serve(args) == 0
    err = capsys.readouterr().err
    urls = re.findall(r"http://[^\s,;)]+/", err)
    assert urls[0] == f"http://localhost:{port}/" and f"http://box.lan:{port}/" in urls
    assert not any("0.0.0.0" in u or "*" in u for u in urls)
    assert "accepted Host names: 127.0.0.1, localhost, [::1], box.lan, *.example.org" in err
    app = web.create_app(requirements=None, warm=False, hosts=cli_web.served_hosts(args.host, args.allow_host))
    with TestClient(app) as c:
        for u in urls:
            assert c.get("/api/tune/progress", headers={"host": u.split("/")[2]}).status_code == 200, u


def test_the_page_offers_only_the_gains_the_scenarios_kind_has():
    # A kind has only its own keys: the open loop ("off") has no kp and kd to slide.
    from qmadrc.scenario import fig5, paper

    keys = {f["key"] for f in web.fields_of(fig5())}
    assert not any(k.startswith(("controller.kp", "controller.kd", "controller.controller_bandwidth")) for k in keys)
    assert "controller.eso_bandwidth.roll" in keys
    assert {"controller.kp.roll", "controller.controller_bandwidth.roll"} <= {f["key"] for f in web.fields_of(paper())}


def test_serving_urls_bracket_an_ipv6_address_once():
    from qmadrc import cli_web

    assert cli_web.serving_urls("[::1]", 8000) == ["http://[::1]:8000/"]
    assert cli_web.serving_urls("::1", 8000) == ["http://[::1]:8000/"]
    assert cli_web.serving_urls("[::]", 8000) == ["http://localhost:8000/"]
    assert cli_web.serving_urls("127.0.0.1", 8000, ["box.lan"]) == ["http://127.0.0.1:8000/", "http://box.lan:8000/"]
