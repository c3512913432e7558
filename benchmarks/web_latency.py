"""The browser page's latencies (issue 14: a slider move redrawn within 100 ms), measured here rather
than asserted in the tests, where a loaded CI machine would fail them.

    python benchmarks/web_latency.py            # or: python benchmarks/run.py --web

Needs the ``web`` extra, selenium, Debian's ``chromium`` and ``chromium-driver``. The server runs on
a free port in a thread of this process; the page is driven in headless Chromium. Rows:

- the API's round trip from a Python client (``POST /api/simulate``, 30 changed designs) and the
  server's own time, against the baseline measured in the same run: a bare ``engine.run`` of the
  same scenario with online metrics (what the server cannot avoid);
- the page's own measurements (``window.qmadrc.latency``) for 30 slider steps: the server, the round
  trip, the drawing of the four figures and the change until the next painted frame.
"""

from __future__ import annotations

import json
import shutil
import socket
import statistics
import threading
import time

CHANGES = 30


def available() -> str | None:
    """None when the page can be measured here, else why not."""
    for mod in ("starlette", "uvicorn", "selenium"):
        try:
            __import__(mod)
        except ImportError:
            return f"{mod} is not installed (pip install '.[web]' selenium)"
    if not (shutil.which("chromium") or shutil.which("chromium-browser")):
        return "no chromium browser (Debian: apt-get install chromium)"
    if not shutil.which("chromedriver"):
        return "no chromedriver (Debian: apt-get install chromium-driver)"
    return None


def _server(app):
    import uvicorn

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    srv = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False))
    th = threading.Thread(target=srv.run, kwargs={"sockets": [sock]}, daemon=True)
    th.start()
    t0 = time.perf_counter()
    while not srv.started:
        if time.perf_counter() - t0 > 60:
            raise RuntimeError("the server did not start within 60 s")
        time.sleep(0.02)
    return srv, th, sock, f"http://127.0.0.1:{sock.getsockname()[1]}"


def _browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or shutil.which("chromium-browser")
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu", "--window-size=1600,1300"):
        opts.add_argument(a)
    return webdriver.Chrome(options=opts, service=Service(executable_path=shutil.which("chromedriver")))


def _stats(xs) -> dict:
    xs = sorted(xs)
    return {"median_ms": statistics.median(xs), "max_ms": xs[-1], "n": len(xs)}


def _api(url: str, changes: int) -> dict:
    import urllib.request

    def post(fields):
        req = urllib.request.Request(url + "/api/simulate", data=json.dumps({"fields": fields}).encode(),
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=60) as r:
            return json.loads(r.read())

    post({})  # the first request may compile
    trip, server = [], []
    for i in range(changes):
        t0 = time.perf_counter()
        d = post({"controller.kp.roll": 80.0 + i, "vehicle.mass": 2.0 + 0.01 * i})
        trip.append(1e3 * (time.perf_counter() - t0))
        server.append(d["server_ms"])
    return {"roundtrip": _stats(trip), "server": _stats(server)}


def _bare_run(changes: int) -> dict:
    from dataclasses import replace

    from qmadrc import engine
    from qmadrc.scenario import Scenario

    s = Scenario()
    cp = replace(s.compile(), log_every=1)
    engine.run(cp, s, online_metrics=True)
    xs = []
    for _ in range(changes):
        t0 = time.perf_counter()
        engine.run(cp, s, online_metrics=True)
        xs.append(1e3 * (time.perf_counter() - t0))
    return _stats(xs)


def _page(url: str, changes: int) -> dict:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    drv = _browser()
    try:
        drv.get(url + "/")

        def settled(n, timeout=60.0):
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < timeout:
                st = drv.execute_script("const S = window.qmadrc; return S ? [S.renders, S.inflight, S.pending] : null;")
                if st and st[0] > n and not st[1] and not st[2]:
                    return st[0]
                time.sleep(0.02)
            raise RuntimeError(f"the page did not redraw within {timeout} s")

        n = settled(0)
        drv.execute_script("window.qmadrc.latency.length = 0;")
        slider = drv.find_element(By.ID, "f-controller_kp_roll-slider")
        for i in range(changes):
            slider.send_keys(Keys.ARROW_LEFT if i % 2 else Keys.ARROW_RIGHT)
            n = settled(n)
        time.sleep(0.2)  # the last entry's painted time is set on the next frame
        lat = drv.execute_script("return window.qmadrc.latency;")
    finally:
        drv.quit()
    return {k: _stats([x[k] for x in lat if k in x]) for k in ("server", "roundtrip", "draw", "painted")}


def measure(changes: int = CHANGES) -> dict:
    why = available()
    if why:
        return {"skipped": why}
    from qmadrc.web import app as web

    app = web.create_app()
    srv, th, sock, url = _server(app)
    try:
        bare = _bare_run(changes)
        api = _api(url, changes)
        page = _page(url, changes)
    finally:
        srv.should_exit = True
        th.join(10)
        sock.close()
    return {"bare_run": bare, "api": api, "page": page, "changes": changes}


def table(w: dict) -> list:
    if "skipped" in w:
        return []
    b = w["bare_run"]["median_ms"]
    rows = [("baseline: bare engine.run, online metrics (ms)", b),
            ("API server time, median (ms)", w["api"]["server"]["median_ms"]),
            ("  ratio to the bare run", w["api"]["server"]["median_ms"] / b),
            ("API round trip from Python, median (ms)", w["api"]["roundtrip"]["median_ms"])]
    for k, what in (("server", "server"), ("roundtrip", "round trip"), ("draw", "drawing of four figures"),
                    ("painted", "slider step to painted frame")):
        rows.append((f"page: {what}, median (ms)", w["page"][k]["median_ms"]))
        rows.append((f"page: {what}, max (ms)", w["page"][k]["max_ms"]))
    return rows


def main():
    w = measure()
    if "skipped" in w:
        print("skipped:", w["skipped"])
        return
    for name, v in table(w):
        print(f"{name:<52} {v:>14.6g}")


if __name__ == "__main__":
    main()
