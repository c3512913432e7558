// qmadrc serve: the page's plotter. One canvas per channel figure, three stacked panels sharing
// the time axis, lines and dashed bound segments. Written for the live redraw: the four figures
// are drawn in a few milliseconds even in a software-rendered browser, where an SVG plotting
// library took about 25 ms per figure (docs/web.md).
"use strict";

const QPlot = (() => {
  const FONT = "12px system-ui, sans-serif";
  const SMALL = "11px system-ui, sans-serif";
  const DASH = {solid: [], dash: [6, 4], dot: [2, 3]};
  const M = {l: 62, r: 10, t: 28, b: 36};  // margins, CSS pixels
  const GAP = 0.05;  // between panels, a fraction of the plot height

  // "Nice" ticks: 1, 2 or 5 times a power of ten, about n of them over [lo, hi].
  function ticks(lo, hi, n) {
    const span = hi - lo;
    if (!(span > 0) || !Number.isFinite(span)) return [lo];
    const raw = span / Math.max(n, 1);
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    const f = raw / p;
    const step = (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * p;
    const out = [];
    for (let v = Math.ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step) {
      out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return out;
  }

  function label(v) {
    const a = Math.abs(v);
    if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(1);
    return String(Number(v.toPrecision(6)));
  }

  // y range of a panel: its traces and bounds, 5 % padding; a flat signal gets +-1 (or +-5 %).
  function yRange(panel) {
    let lo = Infinity, hi = -Infinity;
    for (const tr of panel.traces) {
      const y = tr.y;
      for (let i = 0; i < y.length; i++) {
        const v = y[i];
        if (v === null || !Number.isFinite(v)) continue;
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
    }
    for (const s of panel.shapes || []) {
      for (const v of [s.y0, s.y1]) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    }
    if (!Number.isFinite(lo)) return [-1, 1];
    if (hi - lo < 1e-12 * Math.max(1, Math.abs(hi))) {
      const d = Math.abs(hi) > 0 ? 0.05 * Math.abs(hi) : 1;
      return [lo - d, hi + d];
    }
    const pad = 0.05 * (hi - lo);
    return [lo - pad, hi + pad];
  }

  // Draw fig = {title, xlabel, xrange: [a, b], panels: [{domain: [bottom, top] (0..1), ylabel,
  // traces: [{x, y, color, width, dash}], shapes: [{x0, x1, y0, y1, color, width, dash}]}]}.
  function draw(canvas, fig, cssW, cssH) {
    const dpr = window.devicePixelRatio || 1;
    const W = cssW || canvas.clientWidth || 600, H = cssH || canvas.clientHeight || 450;
    if (canvas.width !== Math.round(W * dpr) || canvas.height !== Math.round(H * dpr)) {
      canvas.width = Math.round(W * dpr);
      canvas.height = Math.round(H * dpr);
    }
    const g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#fff";
    g.fillRect(0, 0, W, H);
    const pw = W - M.l - M.r, ph = H - M.t - M.b;
    const [xa, xb] = fig.xrange;
    const X = (x) => M.l + (x - xa) / (xb - xa) * pw;
    const xt = ticks(xa, xb, Math.max(2, Math.floor(pw / 80)));
    g.font = "600 14px system-ui, sans-serif";
    g.fillStyle = "#222";
    g.textBaseline = "alphabetic";
    g.textAlign = "left";
    g.fillText(fig.title, M.l * 0.3, 19);
    fig.panels.forEach((panel, k) => {
      const [d0, d1] = panel.domain;
      const top = M.t + (1 - d1) * ph, bot = M.t + (1 - d0) * ph - (k === 0 ? 0 : 0);
      const [ya, yb] = yRange(panel);
      const Y = (y) => bot - (y - ya) / (yb - ya) * (bot - top);
      // grid and ticks
      g.lineWidth = 1;
      g.strokeStyle = "#e6e6e6";
      g.setLineDash([]);
      g.beginPath();
      const yt = ticks(ya, yb, Math.max(2, Math.floor((bot - top) / 40)));
      for (const v of yt) { const y = Math.round(Y(v)) + 0.5; g.moveTo(M.l, y); g.lineTo(M.l + pw, y); }
      for (const v of xt) { const x = Math.round(X(v)) + 0.5; g.moveTo(x, top); g.lineTo(x, bot); }
      g.stroke();
      g.strokeStyle = "#999";
      g.strokeRect(M.l + 0.5, Math.round(top) + 0.5, pw, Math.round(bot - top));
      g.font = SMALL;
      g.fillStyle = "#444";
      g.textAlign = "right";
      g.textBaseline = "middle";
      for (const v of yt) g.fillText(label(v), M.l - 4, Y(v));
      g.save();
      g.translate(12, (top + bot) / 2);
      g.rotate(-Math.PI / 2);
      g.textAlign = "center";
      g.font = FONT;
      g.fillText(panel.ylabel, 0, 0);
      g.restore();
      if (k === fig.panels.length - 1) {
        g.textAlign = "center";
        g.textBaseline = "top";
        for (const v of xt) g.fillText(label(v), X(v), bot + 4);
        g.font = FONT;
        g.fillText(fig.xlabel, M.l + pw / 2, bot + 18);
      }
      // curves, clipped to the panel
      g.save();
      g.beginPath();
      g.rect(M.l, top, pw, bot - top);
      g.clip();
      for (const tr of panel.traces) {
        g.strokeStyle = tr.color;
        g.lineWidth = tr.width || 1;
        g.setLineDash(DASH[tr.dash || "solid"]);
        g.beginPath();
        let pen = false;
        const x = tr.x, y = tr.y;
        for (let i = 0; i < y.length; i++) {
          const v = y[i];
          if (v === null || !Number.isFinite(v)) { pen = false; continue; }
          if (pen) g.lineTo(X(x[i]), Y(v)); else { g.moveTo(X(x[i]), Y(v)); pen = true; }
        }
        g.stroke();
      }
      for (const s of panel.shapes || []) {
        g.strokeStyle = s.color;
        g.lineWidth = s.width || 1.5;
        g.setLineDash(DASH[s.dash || "dash"]);
        g.beginPath();
        g.moveTo(X(s.x0), Y(s.y0));
        g.lineTo(X(s.x1), Y(s.y1));
        g.stroke();
      }
      g.restore();
    });
    g.setLineDash([]);
  }

  // The figure as a PNG data URL at the given size (an offscreen canvas; the page's is untouched).
  function toImage(fig, width, height) {
    const c = document.createElement("canvas");
    const dpr = window.devicePixelRatio || 1;
    draw(c, fig, width / dpr, height / dpr);
    return c.toDataURL("image/png");
  }

  return {draw, toImage, ticks};
})();
