// ccm compare page: the methods of one run, frame by frame. Reads the JSON in
// #ccm-data (written by ccm_cli/html/compare.py), draws on canvases, fetches
// nothing. window.ccmPage is the page's state, for tests and the console.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("ccm-data").textContent);
  const M = D.methods.length, F = D.frames.length, N = D.rig.n;
  const B = D.rig.bones.length;

  function decode(b64) {
    const bin = atob(b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Int16Array(bytes.buffer);
  }
  const Q = decode(D.positions), QB = decode(D.bonesData);
  const ox = D.grid.origin[0], oy = D.grid.origin[1], sx = D.grid.step[0], sy = D.grid.step[1];
  // Positions of method m, kept frame f, vertex v.
  function px(m, f, v) { return ox + Q[((m * F + f) * N + v) * 2] * sx; }
  function py(m, f, v) { return oy + Q[((m * F + f) * N + v) * 2 + 1] * sy; }
  function bone(f, b, end) {
    const k = ((f * B + b) * 2 + end) * 2;
    return [ox + QB[k] * sx, oy + QB[k + 1] * sy];
  }

  const FILLS = ["#d6e4f0", "#f3dfc8", "#d8ebd2", "#e6dbef", "#efe8c4", "#f1d4da", "#d2eaea", "#e4ddd3"];
  const STYLE = { outline: "#34495e", bone: "#7b5e3b", cluster: "#d62728", free: "#1f77b4", rigid: "#34495e" };
  const DASHES = { "-": [], "--": [7, 4], ":": [2, 3], "-.": [7, 3, 2, 3] };
  const kinds = D.rig.kinds;
  const partOf = new Int32Array(N);
  D.rig.parts.forEach((p, i) => { for (let v = p.start; v < p.start + p.n; v++) partOf[v] = i; });

  const state = {
    k: 0, playing: false, overlay: false, colour: "parts", reference: D.reference,
    markers: true, timer: null,
  };

  // Largest distance of any method from any other chosen reference, per reference.
  const maxDistance = new Float64Array(M);
  function computeMax(ref) {
    let best = 0;
    for (let m = 0; m < M; m++) {
      if (m === ref) continue;
      for (let f = 0; f < F; f++) for (let v = 0; v < N; v++) {
        const d = Math.hypot(px(m, f, v) - px(ref, f, v), py(m, f, v) - py(ref, f, v));
        if (d > best) best = d;
      }
    }
    return best;
  }
  for (let r = 0; r < M; r++) maxDistance[r] = -1;
  function maxFor(ref) { if (maxDistance[ref] < 0) maxDistance[ref] = computeMax(ref); return maxDistance[ref]; }

  function ramp(t) {
    // light grey -> orange -> dark red
    t = Math.max(0, Math.min(1, t));
    const stops = [[0.85, 0.85, 0.85], [0.99, 0.68, 0.38], [0.70, 0.05, 0.10]];
    const s = t < 0.5 ? 0 : 1, u = t < 0.5 ? t * 2 : (t - 0.5) * 2;
    const a = stops[s], b = stops[s + 1];
    const c = a.map((x, i) => Math.round(255 * (x + (b[i] - x) * u)));
    return `rgb(${c[0]},${c[1]},${c[2]})`;
  }

  // ---- page structure
  const app = document.getElementById("app");
  app.innerHTML = "";
  function el(tag, attrs, parent, text) {
    const e = document.createElement(tag);
    for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }
  el("h1", {}, app, D.title);
  el("p", { class: "sub" }, app, D.command);
  if (D.note) el("p", { class: "note", id: "note" }, app, D.note);

  const controls = el("div", { class: "controls" }, app);
  const play = el("button", { id: "play", type: "button" }, controls, "\u25b6 play");
  const slider = el("input", { id: "frame", type: "range", min: "0", max: String(Math.max(F - 1, 0)), value: "0", step: "1" }, controls);
  const frameLabel = el("span", { class: "frame-label", id: "frame-label" }, controls);
  const overlayLabel = el("label", {}, controls);
  const overlayBox = el("input", { id: "overlay", type: "checkbox" }, overlayLabel);
  overlayLabel.appendChild(document.createTextNode(" overlay"));
  const colourLabel = el("label", {}, controls, "colour ");
  const colourSel = el("select", { id: "colour" }, colourLabel);
  el("option", { value: "parts" }, colourSel, "by part");
  el("option", { value: "distance" }, colourSel, "by distance from");
  const refSel = el("select", { id: "reference" }, controls);
  D.methods.forEach((m, i) => el("option", { value: String(i) }, refSel, m.label));
  refSel.value = String(state.reference);
  const markLabel = el("label", {}, controls);
  const markBox = el("input", { id: "markers", type: "checkbox" }, markLabel);
  markBox.checked = true;
  markLabel.appendChild(document.createTextNode(" markers"));

  const legend = el("div", { class: "legend", id: "legend" }, app);
  const panelsBox = el("div", { class: "panels", id: "panels" }, app);
  el("h2", {}, app, "Close-ups: each control cluster's joint, all methods, 4\u00d7");
  const closeBox = el("div", { class: "closeups", id: "closeups" }, app);
  el("h2", {}, app, "Metrics over time (every frame; the red line is the frame shown)");
  const metricsCanvas = el("canvas", { id: "metrics" }, app);
  el("h2", {}, app, "Summary");
  const table = el("table", { id: "summary" }, app);
  const tooltip = el("div", { id: "tooltip" }, document.body);

  // ---- geometry of the panels
  const view = D.view;
  const vw = view[2] - view[0], vh = view[3] - view[1];
  const avail = Math.max(320, Math.min(1560, (window.innerWidth || 1280) - 40));
  let panelW = Math.min(520, Math.floor((avail - 8 * (M - 1)) / M));
  panelW = Math.max(220, panelW);
  const aspect = vh / vw;
  const panelH = Math.max(120, Math.round(panelW * Math.min(aspect, 1.6)));
  const scale = Math.min(panelW / vw, panelH / vh);
  const cx = (view[0] + view[2]) / 2, cy = (view[1] + view[3]) / 2;
  const dpr = window.devicePixelRatio || 1;

  function makeCanvas(parent, w, h) {
    const c = el("canvas", {}, parent);
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
    c.style.width = w + "px"; c.style.height = h + "px";
    const g = c.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    return [c, g];
  }
  // A mapping from rig units to canvas pixels: centre (x, y) at the canvas centre.
  function mapping(w, h, s, x, y) {
    return { X: (u) => w / 2 + (u - x) * s, Y: (u) => h / 2 - (u - y) * s, s: s };
  }

  // Markers only where the outline leaves room for them (the PNG frames' rule).
  function medianEdge() {
    const L = [];
    for (const p of D.rig.parts) for (let i = 0; i < p.outline; i++) {
      const a = p.start + i, b = p.start + ((i + 1) % p.outline);
      L.push(Math.hypot(px(0, 0, b) - px(0, 0, a), py(0, 0, b) - py(0, 0, a)));
    }
    L.sort((a, b) => a - b);
    return L.length ? L[Math.floor(L.length / 2)] : 1;
  }
  const edge = F > 0 ? medianEdge() : 1;
  const denseAtPanel = F > 0 && edge * scale < 3;
  const denseAtCloseup = F > 0 && edge * 4 * scale < 3;

  let panels = [];
  function buildPanels() {
    panelsBox.innerHTML = "";
    panels = [];
    const list = state.overlay ? [-1] : D.methods.map((_, i) => i);
    for (const m of list) {
      const box = el("div", { class: "panel", "data-method": String(m) }, panelsBox);
      const [c, g] = makeCanvas(box, state.overlay ? Math.min(avail, panelW * 1.6) : panelW, state.overlay ? Math.round(panelH * 1.6) : panelH);
      const w = parseFloat(c.style.width), h = parseFloat(c.style.height);
      const title = el("div", { class: "title" }, box, m < 0 ? "overlay" : D.methods[m].label);
      if (m >= 0) title.style.color = D.methods[m].colour;
      const map = mapping(w, h, Math.min(w / vw, h / vh), cx, cy);
      const panel = { m, canvas: c, g, w, h, map, drawn: null };
      c.addEventListener("mousemove", (ev) => hover(panel, ev));
      c.addEventListener("mouseleave", () => { tooltip.style.display = "none"; });
      panels.push(panel);
    }
  }

  let closeups = [];
  function buildCloseups() {
    closeBox.innerHTML = "";
    closeups = [];
    if (!D.clusters.length) { el("p", { class: "sub" }, closeBox, "this rig has no control clusters"); return; }
    const side = 230;
    for (const cl of D.clusters) {
      const box = el("div", { class: "closeup", "data-cluster": cl.name }, closeBox);
      const [c, g] = makeCanvas(box, side, side);
      el("div", { class: "title" }, box, cl.name);
      const panel = { m: -1, canvas: c, g, w: side, h: side, cluster: cl, map: null, drawn: null };
      c.addEventListener("mousemove", (ev) => hover(panel, ev));
      c.addEventListener("mouseleave", () => { tooltip.style.display = "none"; });
      closeups.push(panel);
    }
  }

  // ---- drawing
  function ring(g, map, m, f, p) {
    g.beginPath();
    for (let i = 0; i < p.outline; i++) {
      const v = p.start + i;
      const X = map.X(px(m, f, v)), Y = map.Y(py(m, f, v));
      if (i === 0) g.moveTo(X, Y); else g.lineTo(X, Y);
    }
    g.closePath();
  }
  function fillPart(g, map, m, f, p, colour) {
    g.fillStyle = colour;
    if (p.triangles.length) {
      g.beginPath();
      for (let t = 0; t < p.triangles.length; t += 3) {
        for (let j = 0; j < 3; j++) {
          const v = p.triangles[t + j];
          const X = map.X(px(m, f, v)), Y = map.Y(py(m, f, v));
          if (j === 0) g.moveTo(X, Y); else g.lineTo(X, Y);
        }
        g.closePath();
      }
      g.fill("nonzero");
    } else {
      ring(g, map, m, f, p);
      g.fill("nonzero");
    }
  }
  function drawBones(g, map, f) {
    g.strokeStyle = STYLE.bone; g.fillStyle = STYLE.bone; g.lineWidth = 1.25; g.setLineDash([]);
    for (let b = 0; b < B; b++) {
      const h = bone(f, b, 0), t = bone(f, b, 1);
      g.beginPath(); g.moveTo(map.X(h[0]), map.Y(h[1])); g.lineTo(map.X(t[0]), map.Y(t[1])); g.stroke();
      g.beginPath(); g.arc(map.X(h[0]), map.Y(h[1]), 2.5, 0, 2 * Math.PI); g.fill();
    }
  }
  function drawMarkers(g, map, m, f, dense) {
    if (!state.markers) return;
    for (let v = 0; v < N; v++) {
      const k = kinds[v];
      if (k === "interior") continue;
      if (dense && k !== "cluster") continue;
      const X = map.X(px(m, f, v)), Y = map.Y(py(m, f, v));
      if (k === "cluster") { g.fillStyle = STYLE.cluster; g.fillRect(X - 3, Y - 3, 6, 6); }
      else if (k === "free") { g.fillStyle = "#fff"; g.strokeStyle = STYLE.free; g.lineWidth = 1.1; g.setLineDash([]); g.beginPath(); g.arc(X, Y, 2.5, 0, 2 * Math.PI); g.fill(); g.stroke(); }
      else { g.fillStyle = STYLE.rigid; g.beginPath(); g.arc(X, Y, 1.25, 0, 2 * Math.PI); g.fill(); }
    }
  }
  function drawDistance(g, map, m, f, ref, top) {
    // Outline edges and vertices coloured by the distance from the reference.
    g.setLineDash([]); g.lineWidth = 2.5;
    for (const p of D.rig.parts) for (let i = 0; i < p.outline; i++) {
      const a = p.start + i, b = p.start + ((i + 1) % p.outline);
      const da = Math.hypot(px(m, f, a) - px(ref, f, a), py(m, f, a) - py(ref, f, a));
      const db = Math.hypot(px(m, f, b) - px(ref, f, b), py(m, f, b) - py(ref, f, b));
      const t = top > 0 ? (da + db) / 2 / top : 0;
      if (t < 0.02) continue; // unmoved: the outline stays as drawn
      g.strokeStyle = ramp(t);
      g.beginPath(); g.moveTo(map.X(px(m, f, a)), map.Y(py(m, f, a))); g.lineTo(map.X(px(m, f, b)), map.Y(py(m, f, b))); g.stroke();
    }
    for (let v = 0; v < N; v++) {
      const d = Math.hypot(px(m, f, v) - px(ref, f, v), py(m, f, v) - py(ref, f, v));
      if (top > 0 && d / top > 0.02) {
        g.fillStyle = ramp(d / top);
        g.beginPath(); g.arc(map.X(px(m, f, v)), map.Y(py(m, f, v)), 2.2, 0, 2 * Math.PI); g.fill();
      }
    }
  }
  function drawMethod(g, map, m, f, opts) {
    const distance = state.colour === "distance";
    D.rig.parts.forEach((p, i) => fillPart(g, map, m, f, p, distance ? "#eeeeee" : FILLS[i % FILLS.length]));
    g.strokeStyle = STYLE.outline; g.lineWidth = 1.5; g.setLineDash([]); g.lineJoin = "round";
    for (const p of D.rig.parts) { ring(g, map, m, f, p); g.stroke(); }
    if (distance && m !== state.reference) drawDistance(g, map, m, f, state.reference, maxFor(state.reference));
    drawBones(g, map, f);
    drawMarkers(g, map, m, f, opts.dense);
  }
  function drawOverlay(g, map, f, dense, closeup) {
    // Every method's outline in its colour, the reference's fill under them.
    D.rig.parts.forEach((p, i) => fillPart(g, map, state.reference, f, p, closeup ? "#f3f3f3" : "#f6f6f6"));
    drawBones(g, map, f);
    g.lineJoin = "round";
    D.methods.forEach((meth, m) => {
      g.strokeStyle = meth.colour; g.lineWidth = closeup ? 2 : 1.6;
      g.setLineDash(DASHES[meth.dash] || []);
      for (const p of D.rig.parts) { ring(g, map, m, f, p); g.stroke(); }
    });
    g.setLineDash([]);
    if (state.colour === "distance") {
      D.methods.forEach((_, m) => { if (m !== state.reference) drawDistance(g, map, m, f, state.reference, maxFor(state.reference)); });
    }
    if (state.markers) {
      D.methods.forEach((meth, m) => {
        for (let v = 0; v < N; v++) {
          const k = kinds[v];
          if (k === "interior" || (dense && k !== "cluster")) continue;
          const X = map.X(px(m, f, v)), Y = map.Y(py(m, f, v));
          g.fillStyle = meth.colour;
          if (k === "cluster") g.fillRect(X - 3, Y - 3, 6, 6);
          else if (closeup) { g.beginPath(); g.arc(X, Y, 2, 0, 2 * Math.PI); g.fill(); }
        }
      });
    }
  }

  function clear(panel) {
    const g = panel.g;
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#fff"; g.fillRect(0, 0, panel.w, panel.h);
  }

  function draw() {
    const f = state.k;
    if (F === 0) return;
    for (const panel of panels) {
      clear(panel);
      if (panel.m < 0) drawOverlay(panel.g, panel.map, f, denseAtPanel, false);
      else drawMethod(panel.g, panel.map, panel.m, f, { dense: denseAtPanel });
      panel.drawn = D.frames[f];
    }
    for (const cu of closeups) {
      const vs = cu.cluster.vertices;
      let x = 0, y = 0;
      for (let m = 0; m < M; m++) for (const v of vs) { x += px(m, f, v); y += py(m, f, v); }
      x /= M * vs.length; y /= M * vs.length;
      cu.map = mapping(cu.w, cu.h, 4 * scale, x, y);
      clear(cu);
      drawOverlay(cu.g, cu.map, f, denseAtCloseup, true);
      cu.drawn = D.frames[f];
    }
    const frame = D.frames[f];
    frameLabel.textContent = `frame ${frame} of ${D.count - 1}  t=${(frame / D.fps).toFixed(3)}s`;
    slider.value = String(f);
    app.setAttribute("data-frame", String(frame));
    drawMetrics();
  }

  // ---- legend and summary
  function buildLegend() {
    legend.innerHTML = "";
    D.methods.forEach((m) => {
      const it = el("span", { class: "item" }, legend);
      const sw = el("span", { class: "swatch" }, it);
      sw.style.borderTopColor = m.colour;
      sw.style.borderTopStyle = m.dash === "-" ? "solid" : m.dash === ":" ? "dotted" : "dashed";
      it.appendChild(document.createTextNode(m.label));
    });
    const items = [["\u25a0", STYLE.cluster, "cluster vertex (sampled)"], ["\u25cb", STYLE.free, "free vertex (on the spline)"], ["\u2022", STYLE.rigid, "rigid vertex (one bone)"], ["\u2014", STYLE.bone, "bone"]];
    for (const [glyph, colour, text] of items) {
      if (denseAtPanel && (text.startsWith("free") || text.startsWith("rigid"))) continue;
      const it = el("span", { class: "item" }, legend);
      const s = el("span", {}, it, glyph); s.style.color = colour; s.style.fontWeight = "bold";
      it.appendChild(document.createTextNode(text));
    }
    if (denseAtPanel) el("span", { class: "item" }, legend, "(free and rigid markers left out: outline too dense)");
    if (state.colour === "distance") {
      const it = el("span", { class: "item", id: "ramp" }, legend);
      it.appendChild(document.createTextNode("distance from " + D.methods[state.reference].label + ": 0"));
      const r = el("span", { class: "ramp" }, it);
      r.style.background = `linear-gradient(to right, ${ramp(0)}, ${ramp(0.5)}, ${ramp(1)})`;
      it.appendChild(document.createTextNode(maxFor(state.reference).toPrecision(3) + " rig units"));
    }
  }
  function buildSummary() {
    const head = el("tr", {}, table);
    for (const h of ["method", "worst area change (% of bind)", "mean area (\u00d7 bind)", "not simple (frames)", "worst own-sample error (rig units)", "sampled positions"]) el("th", {}, head, h);
    for (const s of D.summary) {
      const tr = el("tr", {}, table);
      const fmt = (x, d) => (x === null ? "-" : x.toFixed(d));
      const pct = (x) => (x === null ? "-" : ((x - 1) * 100 >= 0 ? "+" : "") + ((x - 1) * 100).toFixed(2) + "%");
      el("td", {}, tr, s.label); el("td", {}, tr, pct(s.worst_area)); el("td", {}, tr, fmt(s.mean_area, 4));
      el("td", {}, tr, `${s.not_simple}/${s.frames}`);
      el("td", {}, tr, s.worst_own_sample_error === null ? "-" : s.worst_own_sample_error.toPrecision(4));
      el("td", {}, tr, String(s.input_positions));
    }
  }

  // ---- metrics over time
  const ROWS = [["area_ratio", "area / bind (ratio)"], ["perimeter_ratio", "perimeter / bind (ratio)"], ["edge_distortion", "max |edge/bind - 1|"], ["sample_error", "sample error (rig units)"]];
  const metricsW = Math.min(avail, 1100), rowH = 96, padL = 230, padR = 12;
  (function sizeMetrics() {
    const h = ROWS.length * rowH + 24;
    metricsCanvas.width = Math.round(metricsW * dpr); metricsCanvas.height = Math.round(h * dpr);
    metricsCanvas.style.width = metricsW + "px"; metricsCanvas.style.height = h + "px";
  })();
  const mf = D.metrics.frames;
  function fx(frame) {
    const a = mf.length ? mf[0] : 0, b = mf.length ? mf[mf.length - 1] : 1;
    return padL + (b > a ? (frame - a) / (b - a) : 0.5) * (metricsW - padL - padR);
  }
  function drawMetrics() {
    const g = metricsCanvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#fff"; g.fillRect(0, 0, metricsW, ROWS.length * rowH + 24);
    g.font = "12px DejaVu Sans, Verdana, sans-serif";
    ROWS.forEach(([name, label], r) => {
      const top = r * rowH + 6, bottom = top + rowH - 14;
      let lo = Infinity, hi = -Infinity;
      for (const s of D.metrics.series) for (const v of s[name]) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      if (name.endsWith("ratio") && lo <= hi) { lo = Math.min(lo, 1); hi = Math.max(hi, 1); }
      if (!name.endsWith("ratio") && lo <= hi) lo = Math.min(lo, 0);
      if (!(lo <= hi)) { lo = 0; hi = 1; }
      if (hi - lo < 1e-12) { hi += 0.5; lo -= 0.5; }
      const Y = (v) => bottom - (v - lo) / (hi - lo) * (bottom - top);
      g.strokeStyle = "#ddd"; g.lineWidth = 1; g.setLineDash([]);
      g.strokeRect(padL, top, metricsW - padL - padR, bottom - top);
      g.fillStyle = "#333"; g.textAlign = "left"; g.textBaseline = "middle";
      g.fillText(label, 4, (top + bottom) / 2);
      g.textAlign = "right"; g.fillStyle = "#777";
      g.fillText(hi.toPrecision(3), padL - 4, top + 6); g.fillText(lo.toPrecision(3), padL - 4, bottom - 6);
      D.metrics.series.forEach((s, m) => {
        const meth = D.methods[m];
        g.strokeStyle = meth.colour; g.fillStyle = meth.colour; g.lineWidth = 1.5;
        g.setLineDash(DASHES[meth.dash] || []);
        if (name === "sample_error") {
          s[name].forEach((v, i) => { if (v !== null) { g.beginPath(); g.arc(fx(mf[i]), Y(v), 3, 0, 2 * Math.PI); g.fill(); } });
        } else {
          g.beginPath(); let pen = false;
          s[name].forEach((v, i) => {
            if (v === null) { pen = false; return; }
            if (!pen) { g.moveTo(fx(mf[i]), Y(v)); pen = true; } else g.lineTo(fx(mf[i]), Y(v));
          });
          g.stroke();
        }
      });
      g.setLineDash([]);
    });
    if (F) {
      const X = fx(D.frames[state.k]);
      g.strokeStyle = "#d62728"; g.lineWidth = 1.5;
      g.beginPath(); g.moveTo(X, 2); g.lineTo(X, ROWS.length * rowH); g.stroke();
    }
    g.fillStyle = "#333"; g.textAlign = "center"; g.textBaseline = "alphabetic";
    if (mf.length) {
      g.fillText("frame " + mf[0], padL, ROWS.length * rowH + 16);
      g.fillText("frame " + mf[mf.length - 1], metricsW - padR - 20, ROWS.length * rowH + 16);
    }
  }
  metricsCanvas.addEventListener("click", (ev) => {
    const rect = metricsCanvas.getBoundingClientRect();
    const x = ev.clientX - rect.left;
    let best = 0, bestD = Infinity;
    D.frames.forEach((fr, i) => { const d = Math.abs(fx(fr) - x); if (d < bestD) { bestD = d; best = i; } });
    setFrame(best);
  });

  // ---- hover
  function hover(panel, ev) {
    if (!F || !panel.map) return;
    const rect = panel.canvas.getBoundingClientRect();
    const X = ev.clientX - rect.left, Y = ev.clientY - rect.top;
    const f = state.k;
    const methods = panel.m >= 0 ? [panel.m] : D.methods.map((_, i) => i);
    let best = null, bestD = 8;
    for (const m of methods) for (let v = 0; v < N; v++) {
      const d = Math.hypot(panel.map.X(px(m, f, v)) - X, panel.map.Y(py(m, f, v)) - Y);
      if (d < bestD) { bestD = d; best = [m, v]; }
    }
    if (!best) { tooltip.style.display = "none"; return; }
    const [m, v] = best;
    const p = D.rig.parts[partOf[v]];
    const ref = state.reference;
    const dist = Math.hypot(px(m, f, v) - px(ref, f, v), py(m, f, v) - py(ref, f, v));
    tooltip.textContent = `${D.methods[m].label}  frame ${D.frames[f]}\npart ${p.name}  vertex ${v - p.start} (${kinds[v]})\nx ${px(m, f, v).toFixed(3)}  y ${py(m, f, v).toFixed(3)}` + (m !== ref ? `\n${dist.toPrecision(3)} from ${D.methods[ref].label}` : "");
    tooltip.style.display = "block";
    tooltip.style.left = ev.clientX + 14 + "px"; tooltip.style.top = ev.clientY + 10 + "px";
    window.ccmPage.hovered = { method: m, part: p.name, vertex: v - p.start };
  }

  // ---- controls
  function setFrame(k) {
    state.k = Math.max(0, Math.min(F - 1, k | 0));
    draw();
  }
  function tick() {
    if (!state.playing) return;
    setFrame(state.k + 1 >= F ? 0 : state.k + 1);
    state.timer = setTimeout(tick, 1000 / Math.max(1, D.fps / D.stride));
  }
  play.addEventListener("click", () => {
    state.playing = !state.playing;
    play.textContent = state.playing ? "\u23f8 pause" : "\u25b6 play";
    if (state.playing) tick(); else clearTimeout(state.timer);
  });
  slider.addEventListener("input", () => setFrame(parseInt(slider.value, 10)));
  overlayBox.addEventListener("change", () => { state.overlay = overlayBox.checked; buildPanels(); draw(); });
  colourSel.addEventListener("change", () => { state.colour = colourSel.value; buildLegend(); draw(); });
  refSel.addEventListener("change", () => { state.reference = parseInt(refSel.value, 10); buildLegend(); draw(); });
  markBox.addEventListener("change", () => { state.markers = markBox.checked; draw(); });
  document.addEventListener("keydown", (ev) => {
    if (ev.target && ev.target.tagName === "SELECT") return;
    if (ev.key === "ArrowRight") setFrame(state.k + 1);
    else if (ev.key === "ArrowLeft") setFrame(state.k - 1);
    else if (ev.key === " ") { ev.preventDefault(); play.click(); }
  });

  window.ccmPage = {
    data: D,
    state: state,
    setFrame: setFrame,
    frame: () => D.frames[state.k],
    // The positions drawn now for method m, as [[x, y], ...] in rig units.
    positions: (m) => { const out = []; for (let v = 0; v < N; v++) out.push([px(m, state.k, v), py(m, state.k, v)]); return out; },
    drawnFrames: () => panels.map((p) => p.drawn),
    ready: false,
    hovered: null,
  };
  buildPanels(); buildCloseups(); buildLegend(); buildSummary();
  setFrame(0);
  window.ccmPage.ready = true;
})();
