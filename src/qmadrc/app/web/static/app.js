// qmadrc serve: the page. Every change re-simulates (one request in flight, the latest change
// queued behind it), redraws the four channels and the requirements. No external resources.
"use strict";

const S = {
  fields: [], mode: "gains", inflight: false, pending: false, renders: 0, last: null, lastError: null,
  tunePoll: null, bestVersion: 0, latency: [],
};
window.qmadrc = S;  // for the end-to-end test and the curious

const CH = ["altitude", "roll", "pitch", "yaw"];
const $ = (sel) => document.querySelector(sel);

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)};
  const r = await fetch(path, opts);
  const type = r.headers.get("content-type") || "";
  const data = type.includes("json") ? await r.json() : await r.text();
  return {status: r.status, data};
}

// --- fields --------------------------------------------------------------------------------

function toSlider(f, v) {
  if (f.log) {
    const lo = Math.log10(f.min), hi = Math.log10(f.max);
    return Math.round(1000 * (Math.log10(Math.max(v, 1e-300)) - lo) / (hi - lo));
  }
  return Math.round(1000 * (v - f.min) / (f.max - f.min));
}

function fromSlider(f, p) {
  const x = p / 1000;
  if (f.log) {
    const lo = Math.log10(f.min), hi = Math.log10(f.max);
    return Number(Math.pow(10, lo + x * (hi - lo)).toPrecision(5));
  }
  return Number((f.min + x * (f.max - f.min)).toPrecision(5));
}

function buildFields(fields) {
  const box = $("#fields");
  box.textContent = "";
  const groups = {};
  for (const f of fields) {
    let g = groups[f.group];
    if (!g) {
      g = groups[f.group] = document.createElement("fieldset");
      g.className = "group";
      if (f.mode) g.dataset.mode = f.mode;
      const lg = document.createElement("legend");
      lg.textContent = f.group;
      g.appendChild(lg);
      box.appendChild(g);
    }
    const row = document.createElement("div");
    row.className = "field " + f.kind;
    row.dataset.key = f.key;
    const id = "f-" + f.key.replace(/[^a-zA-Z0-9]/g, "_");
    if (f.kind === "bool") {
      const lab = document.createElement("label");
      const cb = document.createElement("input");
      cb.type = "checkbox"; cb.id = id; cb.checked = f.value; cb.dataset.key = f.key;
      cb.addEventListener("change", changed);
      lab.appendChild(cb);
      lab.appendChild(document.createTextNode(" " + f.label));
      row.appendChild(lab);
      f.input = cb;
    } else {
      const lab = document.createElement("label");
      lab.htmlFor = id;
      lab.textContent = f.label + (f.unit ? " (" + f.unit + ")" : "");
      lab.title = f.key;
      const sl = document.createElement("input");
      sl.type = "range"; sl.min = 0; sl.max = 1000; sl.step = 1; sl.id = id + "-slider";
      sl.value = toSlider(f, f.value); sl.dataset.key = f.key;
      const num = document.createElement("input");
      num.type = "number"; num.step = "any"; num.id = id; num.value = f.value; num.dataset.key = f.key;
      sl.addEventListener("input", () => { num.value = fromSlider(f, Number(sl.value)); changed(); });
      num.addEventListener("input", () => {
        const v = Number(num.value);
        if (num.value !== "" && Number.isFinite(v)) sl.value = toSlider(f, v);
        changed();
      });
      row.append(lab, sl, num);
      f.input = num; f.slider = sl;
      if (f.disabled) { num.disabled = sl.disabled = true; row.title = f.disabled; }
    }
    if (f.disabled) {
      const why = document.createElement("div");
      why.className = "hint"; why.textContent = f.disabled;
      row.appendChild(why);
    }
    const err = document.createElement("div");
    err.className = "err"; err.dataset.for = f.key;
    row.appendChild(err);
    g.appendChild(row);
  }
  showMode();
}

function setField(key, value) {
  const f = S.fields.find((x) => x.key === key);
  if (!f) return;
  if (f.kind === "bool") f.input.checked = !!value;
  else { f.input.value = Number(value); f.slider.value = toSlider(f, Number(value)); }  // full precision: the design itself
}

function showMode() {
  for (const g of document.querySelectorAll("#fields fieldset.group")) {
    g.hidden = !!g.dataset.mode && g.dataset.mode !== S.mode;
  }
}

function valueOf(f) {
  if (f.kind === "bool") return f.input.checked;
  const text = f.input.value.trim();
  const v = Number(text);
  // Sent as typed when it is not a number, so that the server's validation names the field.
  return text === "" || !Number.isFinite(v) ? text : v;
}

function collect() {
  const out = {};
  for (const f of S.fields) {
    if ((f.mode && f.mode !== S.mode) || f.disabled) continue;
    out[f.key] = valueOf(f);
  }
  return out;
}

function clearErrors() {
  for (const e of document.querySelectorAll(".err")) e.textContent = "";
  for (const r of document.querySelectorAll(".field.invalid")) r.classList.remove("invalid");
}

function showError(key, message) {
  let shown = false;
  if (key) {
    for (const f of S.fields) {
      if (f.key === key || f.key.startsWith(key + "[") || f.key.startsWith(key + ".")) {
        const row = document.querySelector(`.field[data-key="${CSS.escape(f.key)}"]`);
        if (!row || row.closest("fieldset.group").hidden) continue;
        row.classList.add("invalid");
        if (!shown) row.querySelector(".err").textContent = message;
        shown = true;
      }
    }
    const other = document.querySelector(`.err[data-for="${CSS.escape(key)}"]`);
    if (!shown && other) { other.textContent = message; shown = true; }
  }
  if (!shown) $("#global-error").textContent = message;
}

// --- simulate and draw ------------------------------------------------------------------------

function changed() {
  if (S.inflight) { S.pending = true; return; }
  simulate();
}

async function simulate() {
  S.inflight = true;
  S.pending = false;
  const t0 = performance.now();
  let res;
  try {
    res = await api("/api/simulate", {fields: collect()});
  } catch (e) {
    status("no answer from the server: " + e, true);
    S.inflight = false;
    return;
  }
  const rtt = performance.now() - t0;
  S.inflight = false;
  // A change made meanwhile goes to the server now, and runs there while this answer is drawn.
  if (S.pending) simulate();
  clearErrors();
  if (res.status === 429) {
    status("too many requests: retrying in a second", true);
    setTimeout(changed, 1000);
  } else if (res.status !== 200) {
    S.lastError = res.data;
    showError(res.data && res.data.key, (res.data && res.data.error) || ("HTTP " + res.status));
    status(`refused (HTTP ${res.status})`, true);
  } else if (!res.data.ok) {
    S.lastError = null;
    status(res.data.diverged, true);
    drawRequirements(res.data.requirements);
  } else {
    S.lastError = null;
    S.last = res.data;
    const t1 = performance.now();
    draw(res.data);
    const t2 = performance.now();
    const entry = {server: res.data.server_ms, roundtrip: rtt, draw: t2 - t1, total: t2 - t0};
    S.latency.push(entry);
    // ... and until the browser has painted it: the next frame after the drawing.
    requestAnimationFrame(() => { entry.painted = performance.now() - t0; });
    const warn = (res.data.warnings || []).join("; ");
    status(`server ${res.data.server_ms.toFixed(1)} ms, answer ${rtt.toFixed(0)} ms, drawn ${(t2 - t0).toFixed(0)} ms`
      + (warn ? ` -- warning: ${warn}` : ""), !!warn);
  }
}

function status(text, bad) {
  const el = $("#status");
  el.textContent = text;
  el.classList.toggle("bad", !!bad);
}

// Bounds as dashed segments: green where met, red (and thicker) where violated.
const PANEL = {state: 0, disturbance: 1, input: 2};

function boundShapes(bounds, panels) {
  for (const b of bounds) {
    const line = {color: b.pass ? "rgba(0,140,0,0.8)" : "rgba(220,0,0,0.9)", width: b.pass ? 1.5 : 2.5, dash: "dash"};
    const shapes = panels[PANEL[b.panel]].shapes;
    shapes.push({x0: b.t[0], x1: b.t[1], y0: b.v[0], y1: b.v[1], ...line});
    if (b.abs) shapes.push({x0: b.t[0], x1: b.t[1], y0: -b.v[0], y1: -b.v[1], ...line});
  }
}

const STYLE = {
  state: {color: "#1f77b4", width: 1.6}, estimate: {color: "#ff7f0e", width: 1.2, dash: "dash"},
  reference: {color: "#555", width: 1.2, dash: "dot"}, f_true: {color: "#2ca02c", width: 1.2},
  f_hat: {color: "#d62728", width: 1.2, dash: "dash"}, input: {color: "#9467bd", width: 1.2},
  input_cmd: {color: "#8c564b", width: 1, dash: "dot"},
};
const AXIS = {state: 0, estimate: 0, reference: 0, f_true: 1, f_hat: 1, input: 2, input_cmd: 2};
S.figures = {};

function figure(d, name) {
  const t = d.t, c = d.channels[name], s = d.series[name];
  const panels = [
    {domain: [0.6, 1], ylabel: `${c.symbol} (${c.unit})`, traces: [], shapes: []},
    {domain: [0.32, 0.55], ylabel: `f (${c.disturbance_unit})`, traces: [], shapes: []},
    {domain: [0, 0.27], ylabel: `${c.input_name} (${c.input_unit})`, traces: [], shapes: []},
  ];
  for (const k of Object.keys(STYLE)) panels[AXIS[k]].traces.push({name: k, x: t, y: s[k], ...STYLE[k]});
  boundShapes(c.bounds, panels);
  return {title: `${name}: ${c.label}`, xlabel: "t (s)", xrange: [0, t[t.length - 1]], panels};
}

function draw(d) {
  for (const name of CH) {
    const fig = S.figures[name] = figure(d, name);
    const div = document.getElementById("plot-" + name);
    let cv = div.querySelector("canvas");
    if (!cv) { cv = document.createElement("canvas"); div.appendChild(cv); }
    QPlot.draw(cv, fig, div.clientWidth, div.clientHeight);
    div.data = fig.panels.flatMap((p) => p.traces);  // what is drawn (state first), for tests and the curious
    div.dataset.renders = String(++S.renders);
  }
  drawRequirements(d.requirements);
}

// A channel's figure as a PNG data URL (drawn offscreen at width x height pixels).
S.toImage = (name, width, height) => QPlot.toImage(S.figures[name], width || 1000, height || 760);

function fmt(x) {
  if (x === null || x === undefined) return "-";
  return Math.abs(x) >= 1e4 || (Math.abs(x) < 1e-3 && x !== 0) ? x.toExponential(3) : x.toFixed(4);
}

function drawRequirements(r) {
  const body = $("#req-table tbody");
  body.textContent = "";
  if (!r || !r.name) { $("#objective").textContent = "no requirements (qmadrc serve --requirements FILE)"; return; }
  $("#req-name").textContent = r.name + (r.robust ? " (nominal run; the tuner checks every robust sample)" : "");
  if (r.error) { $("#objective").textContent = r.error; return; }
  const obj = $("#objective");
  obj.textContent = "";
  const b = document.createElement("b");
  b.textContent = "objective " + fmt(r.objective) + "  ";
  const v = document.createElement("span");
  v.className = r.feasible ? "feasible" : "infeasible";
  const nfail = r.rows.filter((x) => !x.pass).length;
  v.textContent = r.feasible ? "all requirements met" : `${nfail} of ${r.rows.length} requirements violated`;
  obj.append(b, v);
  for (const row of r.rows) {
    const tr = document.createElement("tr");
    tr.className = row.pass ? "pass" : "fail";
    tr.dataset.name = row.name;
    const a = document.createElement("td"); a.textContent = row.name;
    const d = document.createElement("td"); d.className = "num"; d.textContent = fmt(row.distance);
    const p = document.createElement("td"); p.className = "verdict"; p.textContent = row.pass ? "pass" : "FAIL";
    tr.append(a, d, p);
    body.appendChild(tr);
  }
}

// --- tuning -----------------------------------------------------------------------------------

async function tuneStart() {
  clearErrors();
  const res = await api("/api/tune/start", {fields: collect(), mode: S.mode, solver: $("#solver").value,
    maxiter: Number($("#maxiter").value)});
  if (res.status !== 202) {
    showError(res.data && res.data.key, (res.data && res.data.error) || ("HTTP " + res.status));
    return;
  }
  S.bestVersion = 0;
  $("#tune-start").disabled = true; $("#tune-stop").disabled = false;
  S.tunePoll = setInterval(tunePoll, 300);
  tuneShow(res.data);
}

function applyBest(best) {
  const c = best.controller;
  if (c.eso_gains) c.eso_gains.forEach((v, i) => setField(`controller.eso_gains[${i}]`, v));
  for (const g of ["kp", "kd", "eso_bandwidth", "controller_bandwidth"]) {
    if (c[g]) for (const [ch, v] of Object.entries(c[g])) setField(`controller.${g}.${ch}`, v);
  }
  changed();
}

function tuneShow(p) {
  const best = p.best;
  const lines = [`${p.state}: iteration ${p.iteration || 0}, ${p.simulations || 0} simulations, ` +
    `${(p.elapsed_s || 0).toFixed(1)} s`];
  if (best) lines.push(`best: objective ${fmt(best.objective)}, max constraint ${fmt(best.max_constraint)}` +
    (best.feasible ? " (feasible)" : " (infeasible)"));
  if (p.message) lines.push(p.message);
  $("#tune-progress").textContent = lines.join("\n");
}

async function tunePoll() {
  const res = await api("/api/tune/progress");
  if (res.status !== 200) return;
  const p = res.data;
  tuneShow(p);
  if (p.best && p.best_version !== S.bestVersion) { S.bestVersion = p.best_version; applyBest(p.best); }
  if (p.state !== "running") {
    clearInterval(S.tunePoll); S.tunePoll = null;
    $("#tune-start").disabled = false; $("#tune-stop").disabled = true;
  }
}

// --- exports ----------------------------------------------------------------------------------

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.appendChild(a);
  a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}

async function exportToml() {
  clearErrors();
  const res = await api("/api/export/toml", {fields: collect()});
  if (res.status !== 200) { showError(res.data && res.data.key, res.data.error); return; }
  download(new Blob([res.data], {type: "application/toml"}), "scenario.toml");
}

async function exportPng() {
  for (const name of CH) {
    if (!S.figures[name]) continue;
    const blob = await (await fetch(S.toImage(name))).blob();
    download(blob, `qmadrc_${name}.png`);
  }
}

// --- start ------------------------------------------------------------------------------------

async function init() {
  const res = await api("/api/state");
  const st = res.data;
  S.fields = st.fields;
  $("#scenario-name").textContent = "scenario: " + st.scenario.name +
    (st.requirements ? "  |  requirements: " + st.requirements.name : "");
  for (const s of st.solvers) {
    const o = document.createElement("option"); o.value = o.textContent = s; $("#solver").appendChild(o);
  }
  buildFields(S.fields);
  for (const r of document.querySelectorAll('input[name="mode"]')) {
    r.addEventListener("change", () => {
      const was = S.mode;
      S.mode = r.value;
      if (S.last && S.last.controller) {
        const c = S.last.controller;  // carry the current design over to the other mode's fields
        for (const ch of Object.keys(c.kp)) {
          if (S.mode === "bandwidth" && was === "gains") {
            setField(`controller.eso_bandwidth.${ch}`, c.eso_gains[ch][0] / 3);
            setField(`controller.controller_bandwidth.${ch}`, Math.sqrt(c.kp[ch]));
          } else if (S.mode === "gains") {
            setField(`controller.kp.${ch}`, c.kp[ch]); setField(`controller.kd.${ch}`, c.kd[ch]);
          }
        }
        if (S.mode === "gains") c.eso_gains.roll.forEach((v, i) => setField(`controller.eso_gains[${i}]`, v));
      }
      showMode();
      changed();
    });
  }
  $("#tune-start").addEventListener("click", tuneStart);
  $("#tune-stop").addEventListener("click", () => api("/api/tune/stop", {}));
  $("#export-toml").addEventListener("click", exportToml);
  $("#export-png").addEventListener("click", exportPng);
  if (!st.requirements) $("#tune-start").disabled = true;
  await simulate();
  const prog = await api("/api/tune/progress");
  if (prog.data.state === "running") {
    $("#tune-start").disabled = true; $("#tune-stop").disabled = false;
    S.tunePoll = setInterval(tunePoll, 300);
  }
}

let resizeTimer = null;
window.addEventListener("resize", () => {
  clearTimeout(resizeTimer);
  resizeTimer = setTimeout(() => { if (S.last) draw(S.last); }, 100);
});

init();
