// The operator's live view: the map (SVG, in pixels; map metres -> pixels in `view`), the planned
// paths, the vehicles as the daemon streams them (server-sent events, /view/stream), a panel per
// vehicle, the alerts and the fleet actions. No libraries, no build step.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
// the whole flown track of every vehicle is kept (the server's /view/tracks has it from the start
// of the flight; the stream's positions are added to it): never more than this many points each
const TRAIL_MAX_POINTS = 4000;
const TRAIL_MIN_STEP_M = 0.03; // a trail point only when the vehicle moved this far
const TRACKS_EVERY_MS = 15000; // while a flight is under way the page asks for the whole tracks this often
const NARROW_PX = 600;         // below this width the key starts folded (it would cover the map)
const ENDED = ["done", "aborted", "failed"];
const UNDER_WAY = ["checking", "arming", "taking off", "running", "holding", "ending"];
const STALE_MS = 1500;         // no frame for this long: the view says so
const MARGIN = { left: 52, bottom: 34, top: 8, right: 8 };
const CONFIRM = {
  start: ["Start the flight?", "Every vehicle is checked, armed, takes off and flies its plan on one fleet clock."],
  abort: ["Abort?", "The fleet holds on its paths, then every vehicle lands where it is."],
};

const $ = (sel, root = document) => root.querySelector(sel);
const el = (tag, attrs = {}, parent = null) => {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
};
const fmt = (x, digits = 2, unit = "") => (x === null || x === undefined) ? "–" : `${x.toFixed(digits)}${unit}`;

const state = {
  scene: null, frame: null, lastFrameAt: 0, frames: [], trails: {}, lrcg: null, selected: null,
  flightState: null, tracksAt: 0,
  view: null,   // {s: px per metre, x0, y0: the map point at the plot's lower-left pixel}
  busy: new Set(),
};

// --- geometry -------------------------------------------------------------------------------
function plotRect() {
  const svg = $("#map");
  const w = svg.clientWidth, h = svg.clientHeight;
  return { x: MARGIN.left, y: MARGIN.top, w: Math.max(10, w - MARGIN.left - MARGIN.right),
           h: Math.max(10, h - MARGIN.top - MARGIN.bottom) };
}
function fitView() {
  if (!state.scene) return;
  const [bx0, by0, bx1, by1] = state.scene.map.bounds_m, r = plotRect();
  // the map beside the key where the pane is wide enough, else under it
  const legend = $("#legend").offsetWidth + 20, w = r.w - legend > 0.6 * r.w ? r.w - legend : r.w;
  const s = Math.min(w / (bx1 - bx0), r.h / (by1 - by0)) * 0.97;
  state.view = { s, x0: bx0 - (w / s - (bx1 - bx0)) / 2, y0: by0 - (r.h / s - (by1 - by0)) / 2 };
}
function px(x, y) {
  const r = plotRect(), v = state.view;
  return [r.x + (x - v.x0) * v.s, r.y + r.h - (y - v.y0) * v.s];
}
function metres(sx, sy) {
  const r = plotRect(), v = state.view;
  return [v.x0 + (sx - r.x) / v.s, v.y0 + (r.y + r.h - sy) / v.s];
}
function niceStep(span, target) {
  const raw = Math.max(span, 1e-9) / target, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}
function points(xy) { return xy.map(([x, y]) => px(x, y).map(v => v.toFixed(1)).join(",")).join(" "); }

// --- the still layers: map, grid, axes, scale, paths, starts, goals, LRCG ---------------------
function drawStatic() {
  if (!state.scene || !state.view) return;
  const r = plotRect();
  for (const id of ["#plot-bg", "#plot-clip-rect"]) {
    const e = $(id);
    e.setAttribute("x", r.x); e.setAttribute("y", r.y); e.setAttribute("width", r.w); e.setAttribute("height", r.h);
  }
  const [bx0, by0, bx1, by1] = state.scene.map.bounds_m;
  const [ix, iy] = px(bx0, by1), img = $("#map-image");
  img.setAttribute("x", ix); img.setAttribute("y", iy);
  img.setAttribute("width", (bx1 - bx0) * state.view.s); img.setAttribute("height", (by1 - by0) * state.view.s);
  if (!img.getAttribute("href")) img.setAttribute("href", "view/map.png");
  drawAxes(r);
  drawScale(r);
  drawNorth(r);
  drawPaths();
  drawLrcg();
}

function drawAxes(r) {
  const grid = $("#layer-grid"), axes = $("#layer-axes");
  grid.replaceChildren(); axes.replaceChildren();
  const [xa, ya] = metres(r.x, r.y + r.h), [xb, yb] = metres(r.x + r.w, r.y);
  const step = niceStep(Math.max(xb - xa, yb - ya), Math.max(4, Math.round(Math.max(r.w, r.h) / 90)));
  const digits = step < 1 ? Math.ceil(-Math.log10(step)) : 0;
  el("line", { x1: r.x, y1: r.y + r.h, x2: r.x + r.w, y2: r.y + r.h, class: "axis-line" }, axes);
  el("line", { x1: r.x, y1: r.y, x2: r.x, y2: r.y + r.h, class: "axis-line" }, axes);
  for (let x = Math.ceil(xa / step) * step; x <= xb + 1e-9; x += step) {
    const [sx] = px(x, 0);
    el("line", { x1: sx, y1: r.y, x2: sx, y2: r.y + r.h, class: "grid-line" }, grid);
    el("line", { x1: sx, y1: r.y + r.h, x2: sx, y2: r.y + r.h + 5, class: "tick" }, axes);
    const t = el("text", { x: sx, y: r.y + r.h + 17, "text-anchor": "middle", class: "tick-label" }, axes);
    t.textContent = x.toFixed(digits);
  }
  for (let y = Math.ceil(ya / step) * step; y <= yb + 1e-9; y += step) {
    const [, sy] = px(0, y);
    el("line", { x1: r.x, y1: sy, x2: r.x + r.w, y2: sy, class: "grid-line" }, grid);
    el("line", { x1: r.x - 5, y1: sy, x2: r.x, y2: sy, class: "tick" }, axes);
    const t = el("text", { x: r.x - 8, y: sy + 4, "text-anchor": "end", class: "tick-label" }, axes);
    t.textContent = y.toFixed(digits);
  }
  const tx = el("text", { x: r.x + r.w - 4, y: r.y + r.h + 30, "text-anchor": "end", class: "axis-title" }, axes);
  tx.textContent = "x (m, map frame)";
  const ty = el("text", { x: 12, y: r.y + 12, class: "axis-title",
                          transform: `rotate(-90 12 ${r.y + 12})`, "text-anchor": "end" }, axes);
  ty.textContent = "y (m)";
}

function drawScale(r) {
  const g = $("#layer-scale");
  g.replaceChildren();
  const len = niceStep(140 / state.view.s, 1);
  const w = len * state.view.s, x = r.x + r.w - w - 22, y = r.y + r.h - 16;  // bottom right, clear of the legend
  el("rect", { x: x - 8, y: y - 20, width: w + 16, height: 32, rx: 3, class: "scale-back" }, g);
  el("rect", { x, y, width: w, height: 6, class: "scale-bar" }, g);
  el("rect", { x, y, width: w / 2, height: 6, class: "scale-bar scale-bar-dark" }, g);
  const t = el("text", { x: x + w / 2, y: y - 5, "text-anchor": "middle", class: "scale-label" }, g);
  t.textContent = len >= 1 ? `${len} m` : `${Math.round(len * 100)} cm`;
}

// north in the map frame: the map is the ENU frame turned by yaw (counter-clockwise)
function drawNorth(r) {
  const g = $("#layer-scale"), yaw = state.scene.geo ? state.scene.geo.yaw_deg : 0;
  const cx = r.x + 28, cy = r.y + 58;
  const n = el("g", { transform: `translate(${cx},${cy}) rotate(${yaw})`, class: "north" }, g);
  el("circle", { r: 17, class: "north-back" }, n);
  el("path", { d: "M0,-13 L6,5 L0,1 L-6,5 Z", class: "north-arrow" }, n);
  const t = el("text", { y: 15, "text-anchor": "middle", class: "north-label" }, n);
  t.textContent = "N";
}

function drawPaths() {
  const paths = $("#layer-paths"), ends = $("#layer-ends");
  paths.replaceChildren(); ends.replaceChildren();
  for (const v of state.scene.vehicles) {
    const p = state.scene.paths[v.name];
    if (p) {
      el("polyline", { points: points(p.xy_m), class: state.selected === v.name ? "path selected" : "path",
                       stroke: v.colour, "data-name": v.name }, paths);
      drawTimeMarks(v, p.marks || [], paths);
    }
    if (v.start_m) {
      const [sx, sy] = px(...v.start_m);
      el("circle", { cx: sx, cy: sy, r: 5.5, class: "start", stroke: v.colour }, ends);
    }
    const [gx, gy] = px(...v.goal_m);
    el("rect", { x: gx - 5, y: gy - 5, width: 10, height: 10, class: "goal", fill: v.colour, "data-name": v.name }, ends);
  }
}

// a dot on the planned path every time_mark_s of fleet time; the times written next to the dots of
// the selected vehicle, or of every vehicle when the map is zoomed in far enough to read them
function drawTimeMarks(v, marks, parent) {
  const labelled = state.selected === v.name || state.view.s > 45;
  const g = el("g", { class: "time-marks", "data-name": v.name }, parent);
  for (const [t, x, y] of marks) {
    const [sx, sy] = px(x, y);
    const dot = el("circle", { cx: sx, cy: sy, r: 2.8, class: "time-mark", stroke: v.colour }, g);
    el("title", {}, dot).textContent = `${v.name} at τ ${t} s (plan)`;
    if (labelled) el("text", { x: sx + 4, y: sy - 4, class: "time-label" }, g).textContent = `${t}s`;
  }
}

// where each hold began and where the verdict's first violation was (frame.marks)
function drawMarks() {
  const g = $("#layer-marks"), f = state.frame;
  g.replaceChildren();
  if (!f || !f.marks || !state.view) return;
  for (const h of f.marks.holds) {
    for (const [name, [x, y]] of Object.entries(h.points)) {
      const [sx, sy] = px(x, y);
      const m = el("g", { class: "hold-mark", transform: `translate(${sx.toFixed(1)},${sy.toFixed(1)})`, "data-name": name }, g);
      el("circle", { r: 6, class: "hold-back" }, m);
      el("rect", { x: -3, y: -3.5, width: 2, height: 7, class: "hold-bar" }, m);
      el("rect", { x: 1, y: -3.5, width: 2, height: 7, class: "hold-bar" }, m);
      el("title", {}, m).textContent = `hold at τ ${fmt(h.tau_s, 1, " s")}: ${h.why} (${name} planned here)`;
    }
  }
  const v = f.marks.first_violation;
  if (v) {
    v.points.forEach(([x, y], i) => {
      const [sx, sy] = px(x, y);
      const m = el("g", { class: "violation-mark", transform: `translate(${sx.toFixed(1)},${sy.toFixed(1)})` }, g);
      el("circle", { r: 11, class: "violation-ring" }, m);
      el("title", {}, m).textContent = `first violation: ${v.label}`;
      if (i === 0) el("text", { x: 14, y: 4, class: "violation-label" }, m).textContent = v.label;
    });
  }
}

function drawLrcg() {
  const g = $("#layer-lrcg");
  g.replaceChildren();
  if (!$("#show-lrcg").checked || !state.lrcg) return;
  const s = state.view.s;
  for (const ch of state.lrcg.channels) {
    ch.centres.forEach(([x, y], i) => {
      const [cx, cy] = px(x, y);
      el("circle", { cx, cy, r: ch.radii[i] * s, class: "lrcg-disc" }, g);
    });
  }
  for (const ch of state.lrcg.channels) el("polyline", { points: points(ch.centres), class: "lrcg-line" }, g);
  for (const [x, y] of state.lrcg.vertices) {
    const [cx, cy] = px(x, y);
    el("circle", { cx, cy, r: 3.5, class: "lrcg-vertex" }, g);
  }
}

// --- the moving layers: trails, planned positions, vehicles -----------------------------------
function colourOf(name) {
  const v = state.scene && state.scene.vehicles.find(u => u.name === name);
  return v ? v.colour : "#bbb";
}

function drawDynamic() {
  const f = state.frame;
  if (!f || !state.view) return;
  const trails = $("#layer-trails"), targets = $("#layer-targets"), layer = $("#layer-vehicles");
  trails.replaceChildren(); targets.replaceChildren();
  const rings = $("#show-rings").checked, dmin = f.d_min_m;
  for (const v of f.vehicles) {
    const colour = colourOf(v.name), trail = state.trails[v.name] || [];
    if (trail.length > 1) {
      const pts = points(trail);
      el("polyline", { points: pts, class: "trail-casing", "data-name": v.name }, trails);
      el("polyline", { points: pts, class: "trail", stroke: colour, "data-name": v.name }, trails);
    }
    if (v.target_m) {
      const [tx, ty] = px(...v.target_m);
      el("path", { d: `M${tx},${ty - 7} L${tx + 7},${ty} L${tx},${ty + 7} L${tx - 7},${ty} Z`, class: "target", stroke: colour }, targets);
    }
    let g = layer.querySelector(`g.vehicle[data-name="${v.name}"]`);
    if (!v.xy_m) { if (g) g.remove(); continue; }
    if (!g) g = makeMarker(v.name, colour, layer);
    const [sx, sy] = px(...v.xy_m);
    g.setAttribute("transform", `translate(${sx.toFixed(1)},${sy.toFixed(1)})`);
    g.dataset.x = v.xy_m[0]; g.dataset.y = v.xy_m[1];
    g.classList.toggle("lost", v.link === "lost");
    g.classList.toggle("selected", state.selected === v.name);
    const arrow = g.querySelector(".arrow"), dot = g.querySelector(".dot");
    const heading = v.heading_deg;
    arrow.style.display = heading === null || heading === undefined ? "none" : "";
    dot.style.display = heading === null || heading === undefined ? "" : "none";
    if (heading !== null && heading !== undefined) arrow.setAttribute("transform", `rotate(${(90 - heading).toFixed(1)})`);
    const ring = g.querySelector(".ring");
    ring.setAttribute("r", (dmin / 2) * state.view.s);
    ring.style.display = rings ? "" : "none";
  }
  drawMarks();
}

function makeMarker(name, colour, layer) {
  const g = el("g", { class: "vehicle", "data-name": name }, layer);
  el("circle", { r: 1, class: "ring", stroke: colour }, g);
  // an arrowhead pointing up (screen -y); rotated to the heading (map degrees, counter-clockwise from +x)
  el("path", { d: "M0,-11 L8,8 L0,4 L-8,8 Z", class: "marker-body arrow", fill: colour }, g);
  el("circle", { r: 6.5, class: "marker-body dot", fill: colour }, g);
  const t = el("text", { x: 11, y: -9, class: "marker-label" }, g);
  t.textContent = name;
  g.addEventListener("click", () => select(name));
  return g;
}

// a vehicle's track while it is off the ground: the stream's positions added to what /view/tracks gave
function recordTrails(f) {
  for (const v of f.vehicles) {
    if (!v.xy_m || !v.armed) continue;
    const t = state.trails[v.name] || (state.trails[v.name] = []);
    const last = t[t.length - 1];
    if (!last || Math.hypot(v.xy_m[0] - last[0], v.xy_m[1] - last[1]) >= TRAIL_MIN_STEP_M) t.push(v.xy_m);
    if (t.length > TRAIL_MAX_POINTS) state.trails[v.name] = t.filter((_, i) => i % 2 === 0 || i === t.length - 1);
  }
}

async function loadTracks() {
  state.tracksAt = performance.now();
  try {
    const { body } = await api("GET", "/view/tracks");
    for (const [name, xy] of Object.entries(body.tracks)) {
      // the server's track is the whole flight; what the stream added since it was read is kept
      const live = state.trails[name] || [], last = xy[xy.length - 1];
      const k = last ? live.findIndex(p => Math.hypot(p[0] - last[0], p[1] - last[1]) < 1e-6) : -1;
      state.trails[name] = xy.concat(k >= 0 ? live.slice(k + 1) : []);
    }
    drawDynamic();
  } catch (err) { log(`tracks: ${err.message}`, "error"); }
}

// a new flight starts with no tracks; an ended one's whole tracks are read once more
function flightChanged(previous, now) {
  if (UNDER_WAY.includes(now) && !UNDER_WAY.includes(previous)) { state.trails = {}; }
  if (ENDED.includes(now) && !ENDED.includes(previous)) loadTracks();
}

// --- panels -----------------------------------------------------------------------------------
function buildLegend() {
  const box = $("#legend-vehicles");
  box.replaceChildren();
  for (const v of state.scene.vehicles) {
    const d = document.createElement("div");
    d.className = "legend-vehicle";
    d.innerHTML = `<span class="swatch" style="background:${v.colour}"></span><span></span>`;
    d.lastChild.textContent = v.name;
    box.appendChild(d);
  }
}

function card(name) {
  let c = document.querySelector(`.vehicle-card[data-vehicle="${name}"]`);
  if (c) return c;
  c = $("#vehicle-card").content.firstElementChild.cloneNode(true);
  c.dataset.vehicle = name;
  c.style.setProperty("--c", colourOf(name));
  $(".vname", c).textContent = name;
  c.addEventListener("click", () => select(name));
  $("#vehicles").appendChild(c);
  return c;
}

function setField(c, field, text, cls = "") {
  const e = $(`[data-field="${field}"]`, c);
  e.textContent = text;
  if (e.tagName === "DD") e.className = cls;
  return e;
}

function updatePanels(f) {
  const fl = f.flight;
  const badge = $("#fleet-state");
  badge.textContent = fl.state; badge.dataset.state = fl.state;
  $("#tau").textContent = fl.tau_s === null ? "–" : `${fl.tau_s.toFixed(1)} s` + (fl.end_s ? ` / ${fl.end_s.toFixed(1)} s` : "");
  $("#rate").textContent = fmt(fl.rate, 2);
  $("#behind").textContent = fmt(fl.behind_s, 1, " s");
  updateSeparation(f.separation, fl.state);
  updateSummary(f.summary);
  for (const v of f.vehicles) {
    const c = card(v.name);
    c.classList.toggle("selected", state.selected === v.name);
    const a = setField(c, "activity", v.activity || "–");
    a.dataset.activity = v.activity || "";
    const link = setField(c, "link", v.link === "ok" ? `link ok · ${fmt(v.link_age_s, 1, " s")}` :
                          v.link === "lost" ? `LINK LOST · ${fmt(v.link_age_s, 1, " s")}` :
                          v.link === "quiet after landing" ? "landed · quiet" :
                          v.link === "closed" ? "link closed" : (v.link || "no link"));
    link.title = v.link === "quiet after landing" ? "the flight has ended and this vehicle said it was disarmed: " +
      "it has stopped sending (switched off, or its link was closed)" :
      v.link === "closed" ? "the ground station has closed this link: what is shown is the last telemetry" : "";
    link.dataset.link = v.link || "";
    if (v.link === "never connected") continue;
    const mode = setField(c, "mode", `${v.mode || "?"} · ${v.armed ? "armed" : "disarmed"}`);
    mode.dataset.armed = v.armed ? "yes" : "no";
    const gpsBad = !v.gps_fix || !/3D|DGPS|RTK|static|PPP/.test(v.gps_fix);
    setField(c, "gps", v.gps_fix ? `${v.gps_fix} · ${v.satellites ?? "?"} sat` : "–", gpsBad ? "warn" : "");
    const bat = v.battery_pct === null || v.battery_pct === undefined || v.battery_pct < 0 ? "–" : `${v.battery_pct} %`;
    setField(c, "battery", `${bat}${v.battery_v ? ` · ${v.battery_v.toFixed(2)} V` : ""}`,
             v.battery_pct !== null && v.battery_pct >= 0 && v.battery_pct < 25 ? "warn" : "");
    setField(c, "mission", v.mission_seq === null || v.mission_seq === undefined ? "–" : String(v.mission_seq));
    const e = v.schedule_error_m;
    setField(c, "schedule", e === null || e === undefined ? "–" : `${e.toFixed(2)} m`, e > 0.2 ? "bad" : e > 0.1 ? "warn" : "");
    const n = v.nearest;
    setField(c, "nearest", n ? `${n.name} · ${n.distance_m.toFixed(2)} m` : "–",
             n && n.distance_m < f.d_min_m ? "bad" : n && n.distance_m < 1.5 * f.d_min_m ? "warn" : "");
    setField(c, "position", v.xy_m ? `${v.xy_m[0].toFixed(2)}, ${v.xy_m[1].toFixed(2)} m` : "no position");
    setField(c, "motion", `${fmt(v.alt_rel_m, 1, " m")} · ${fmt(v.speed_m_s, 2, " m/s")}`);
    setField(c, "status_text", v.trouble ? `holds the fleet: ${v.trouble}` : v.status_text ? `“${v.status_text}”` : "");
  }
  const list = $("#alerts");
  list.replaceChildren();
  for (const a of f.alerts) {
    const li = document.createElement("li");
    li.className = a.level; li.textContent = a.text;
    list.appendChild(li);
  }
  if (!f.alerts.length) list.innerHTML = '<li class="none">none</li>';
  $("#alert-count").textContent = f.alerts.length ? `(${f.alerts.length})` : "";
  updateButtons(f.actions);
  const j = f.job;
  $("#job").textContent = j ? `${j.kind}: ${j.stage || j.state}${j.elapsed_s !== null && j.elapsed_s !== undefined ? ` · ${j.elapsed_s.toFixed(1)} s` : ""}` : "";
}

function refreshButtons() { updateButtons(state.frame ? state.frame.actions : null); }

// which actions make sense now is the server's word (frame.actions: null, or why not); until the
// first frame only abort is enabled. Plan, upload and start wait for one another here too.
function updateButtons(why) {
  const offered = new Set(state.scene ? state.scene.actions : []);
  for (const b of document.querySelectorAll("#actions button")) {
    const a = b.dataset.action;
    b.hidden = !offered.has(a);
    const reason = why ? why[a] : (a === "abort" ? null : "waiting for the station");
    const blocked = ["plan", "upload", "start"].includes(a) && state.busy.size > 0;
    b.disabled = blocked || state.busy.has(a) || (reason !== null && reason !== undefined);
    b.title = reason ? `${b.dataset.what} — not now: ${reason}` : b.dataset.what;
  }
}

function pairText(p, dmin) {
  if (!p) return ["–", ""];
  const who = p.pair ? p.pair.join(" – ") : "?";
  const cls = p.distance_m < dmin ? "bad" : p.distance_m < 1.5 * dmin ? "warn" : "";
  return [`${who}  ${p.distance_m.toFixed(2)} m`, cls];
}

// the fleet's closest pair now and so far, against d_min: "is the fleet safe?" in one place
function updateSeparation(sep, flightState) {
  if (!sep) return;
  const d = sep.d_min_m, airborne = UNDER_WAY.includes(flightState);
  const [nowText, nowCls] = pairText(sep.now, d);
  const now = $("#sep-now");
  now.textContent = `${nowText}  (d_min ${d} m)`;
  now.className = airborne ? nowCls : "";
  const s = sep.so_far, far = $("#sep-so-far");
  const [farText, farCls] = pairText(s, d);
  const when = !s || s.t_s === null || s.t_s === undefined ? "" :
    s.time_axis === "tau" ? ` at τ ${s.t_s.toFixed(1)} s` : ` at t ${s.t_s.toFixed(1)} s`;
  far.textContent = s ? `${farText}${when}` : "–";
  far.className = farCls;
  far.title = s ? s.source : "no flight yet";
}

function row(table, cells, cls = "") {
  const tr = document.createElement("tr");
  if (cls) tr.className = cls;
  for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.appendChild(td); }
  table.appendChild(tr);
}

// the summary of the flight that ended (frame.summary): built again only when it changes
function updateSummary(sm) {
  const box = $("#summary-box"), badge = $("#verdict");
  const key = JSON.stringify(sm);
  if (key === state.summaryKey) return;
  state.summaryKey = key;
  box.hidden = !sm;
  badge.hidden = !(sm && sm.verdict);
  // a failed flight's map must not look like a good one's: it gets a red frame
  $("#map-pane").dataset.verdict = !sm || !sm.verdict ? "" : sm.verdict.ok ? "ok" : "failed";
  if (!sm) return;
  const out = $("#summary");
  out.replaceChildren();
  const v = sm.verdict;
  const line = document.createElement("div");
  line.className = "verdict-line" + (v && !v.ok ? " bad" : "");
  line.textContent = v ? v.line : `flight ${sm.state}: judging what flew…`;
  out.appendChild(line);
  if (v) { badge.textContent = v.ok ? "FLIGHT OK" : "FLIGHT FAILED"; badge.dataset.ok = v.ok ? "yes" : "no"; }
  const dl = document.createElement("dl");
  const item = (k, text, cls = "") => {
    const dt = document.createElement("dt"), dd = document.createElement("dd");
    dt.textContent = k; dd.textContent = text; dd.className = cls; dl.append(dt, dd);
  };
  item("flight", `${sm.state}${sm.error ? `: ${sm.error}` : ""}`, sm.state === "done" ? "" : "bad");
  item("flight time", `${fmt(sm.flight_s, 1, " s")} for a ${fmt(sm.plan_s, 1, " s")} plan` +
       (sm.behind_s !== null && sm.behind_s !== undefined ? ` (${sm.behind_s.toFixed(1)} s behind it)` : ""));
  item("clock", `below full rate ${fmt(sm.slow_s, 1, " s")}, stood still ${fmt(sm.stopped_s, 1, " s")}` +
       (sm.end_tau_s !== null && sm.end_tau_s !== undefined ? `, ended at τ ${sm.end_tau_s.toFixed(1)} s` : ""));
  const fl = sm.flown;
  if (fl) {
    const where = fl.xy_m ? ` near (${fl.xy_m[0].toFixed(2)}, ${fl.xy_m[1].toFixed(2)}) m` : "";
    const when = fl.t_s !== null && fl.t_s !== undefined ? ` at t ${fl.t_s.toFixed(1)} s` : "";
    item("separation", `${fmt(fl.min_separation_m, 3, " m")} between ${fl.pair ? fl.pair.join(" and ") : "–"}${when}${where}` +
         ` (d_min ${sm.d_min_m} m)`, fl.min_separation_m < sm.d_min_m ? "bad" : "");
    item("clearance", `${fmt(fl.min_clearance_m, 3, " m")} beyond the UAV radius (${sm.uav_radius_m} m), ${fl.clearance_uav || "–"}`,
         fl.min_clearance_m < 0 ? "bad" : "");
    item("judged", `${fl.source} by planner.verify: ${fl.violations ? `${fl.violations} violation(s)` : "no violation"}`,
         fl.violations ? "bad" : "");
  }
  item("holds", sm.holds.length ? `${sm.holds.length}` : "none");
  out.appendChild(dl);
  if (sm.holds.length) {
    const ul = document.createElement("ul");
    for (const h of sm.holds) {
      const li = document.createElement("li");
      li.textContent = `τ ${fmt(h.tau_s, 1, " s")}: ${h.why}`;
      ul.appendChild(li);
    }
    out.appendChild(ul);
  }
  const table = document.createElement("table");
  table.innerHTML = "<tr><th>vehicle</th><th>arrival error</th><th>largest tracking error</th></tr>";
  for (const a of sm.arrivals) {
    const arr = a.arrival_error_s === null || a.arrival_error_s === undefined ? (a.lost ? "lost" : "did not arrive")
      : `${a.arrival_error_s >= 0 ? "+" : ""}${a.arrival_error_s.toFixed(2)} s`;
    row(table, [a.name, arr, fmt(a.max_error_m, 3, " m")], a.arrival_error_s === null ? "bad" : "");
  }
  out.appendChild(table);
  if (v && v.problems.length > 1) {
    const ul = document.createElement("ul");
    for (const p of v.problems.slice(1)) { const li = document.createElement("li"); li.textContent = p; ul.appendChild(li); }
    out.appendChild(ul);
  }
}

function select(name) {
  state.selected = state.selected === name ? null : name;
  const c = document.querySelector(`.vehicle-card[data-vehicle="${name}"]`);
  if (c && state.selected) c.scrollIntoView({ block: "nearest" });
  if (state.scene) drawPaths();
  drawDynamic();
}

function log(text, level = "") {
  const li = document.createElement("li");
  li.className = level;
  li.innerHTML = `<span class="when">${new Date().toLocaleTimeString()}</span>`;
  li.appendChild(document.createTextNode(text));
  const ul = $("#log");
  ul.insertBefore(li, ul.firstChild);
  while (ul.children.length > 50) ul.lastChild.remove();
}

// --- actions: a direct JSON answer, or 202 {"job": id} followed on /jobs/{id} -------------------
async function api(method, path) {
  const r = await fetch(path.replace(/^\//, ""), { method, headers: { Accept: "application/json" } });
  let body = null;
  try { body = await r.json(); } catch (_) { body = null; }
  if (!r.ok) throw new Error(detailOf(body) || `${r.status} ${r.statusText}`);
  return { status: r.status, body };
}

function detailOf(body) {
  if (!body) return null;
  const d = body.detail !== undefined ? body.detail : body.error;
  if (d === undefined || d === null) return null;
  if (typeof d === "string") return d;
  if (d.detail) return d.detail;
  return JSON.stringify(d);
}

async function followJob(id) {
  for (;;) {
    const { body } = await api("GET", `/jobs/${encodeURIComponent(id)}`);
    if (body.state === "done") return body.result;
    if (body.state === "failed" || body.state === "cancelled") throw new Error(detailOf(body) || `the job ${body.state}`);
    await new Promise(res => setTimeout(res, 300));
  }
}

function summary(action, result) {
  // hold and resume answer at once, before the clock has stopped or run: the panels show the rest
  if (action === "hold") return "hold: the fleet clock is stopping, every vehicle brakes on its path";
  if (action === "resume") return "resume: the fleet clock runs again";
  if (!result || typeof result !== "object") return `${action}: done`;
  if (result.status && "sum_of_arrival_times_s" in result)
    return `plan: ${result.status}, sum of arrival times ${fmt(result.sum_of_arrival_times_s, 1, " s")}` +
      (result.encoded_min_separation_m !== undefined ? `, min separation ${fmt(result.encoded_min_separation_m, 2, " m")}` : "");
  if (result.state) return `${action}: flight ${result.state}` + (result.error ? ` (${result.error})` : "");
  if (result.flight && result.flight.state) return `${action}: flight ${result.flight.state}`;
  const table = result.vehicles && typeof result.vehicles === "object" ? result.vehicles : result;
  const per = Object.entries(table).filter(([, r]) => r && typeof r === "object" && "ok" in r);
  if (per.length) {
    const bad = per.filter(([, r]) => !r.ok);
    return `${action}: ${per.length - bad.length}/${per.length} vehicles ok` +
      (bad.length ? ` — ${bad.map(([n, r]) => `${n}: ${r.error || "failed"}`).join("; ")}` : "");
  }
  return `${action}: done`;
}

function confirmAction(action) {
  if (!CONFIRM[action]) return Promise.resolve(true);
  const [title, text] = CONFIRM[action];
  $("#confirm-title").textContent = title;
  $("#confirm-text").textContent = text;
  $("#confirm-ok").textContent = action === "abort" ? "Abort" : "Start";
  $("#confirm-ok").className = action === "abort" ? "danger" : "go";
  const modal = $("#confirm");
  modal.hidden = false;
  return new Promise(resolve => {
    const done = ok => { modal.hidden = true; $("#confirm-ok").onclick = $("#confirm-cancel").onclick = null; resolve(ok); };
    $("#confirm-ok").onclick = () => done(true);
    $("#confirm-cancel").onclick = () => done(false);
  });
}

// plan and upload keep the buttons that start something else busy until their job ends; a start's
// job lasts the whole flight, which hold, resume and abort must be free to act on
async function act(action, button) {
  if (!(await confirmAction(action))) { log(`${action}: cancelled`); return; }
  state.busy.add(action);
  button.classList.add("busy");
  refreshButtons();
  log(`${action}…`);
  let job = null;
  try {
    const { status, body } = await api("POST", `/${action}`);
    if (status === 202 && body && body.job !== undefined) {
      job = followJob(body.job);
      if (action === "start") {
        log(`start: accepted, the flight follows on the map`);
        job.then(r => log(summary(action, r)), err => log(`start: ${err.message}`, "error"));
        return;
      }
      log(summary(action, await job));
    } else {
      log(summary(action, body));
    }
    if (action === "plan") await loadScene();
  } catch (err) {
    log(`${action} refused: ${err.message}`, "error");
  } finally {
    state.busy.delete(action);
    button.classList.remove("busy");
    refreshButtons();
  }
}

// --- data ---------------------------------------------------------------------------------------
async function loadScene() {
  const { body } = await api("GET", "/view/plan");
  const first = !state.scene;
  state.scene = body;
  if (first) fitView();
  const p = body.plan;
  $("#plan-summary").textContent = p ? `plan ${p.status}, ends at ${fmt(p.end_s, 1, " s")}` : "no plan yet";
  const geo = body.geo;
  $("#origin").textContent = geo ? `origin ${geo.lat_deg.toFixed(6)}°, ${geo.lon_deg.toFixed(6)}° · yaw ${geo.yaw_deg}°` : "";
  buildLegend();
  $("#key-mark-text").textContent = `every ${body.time_mark_s} s of plan`;
  for (const v of body.vehicles) card(v.name);
  drawStatic();
  drawDynamic();
}

function connect() {
  const es = new EventSource("view/stream");
  es.onmessage = ev => {
    const f = JSON.parse(ev.data);
    state.frame = f;
    state.lastFrameAt = performance.now();
    state.frames.push(state.lastFrameAt);
    while (state.frames.length && state.lastFrameAt - state.frames[0] > 2000) state.frames.shift();
    if (f.flight.state !== state.flightState) {
      const previous = state.flightState;
      state.flightState = f.flight.state;
      flightChanged(previous, f.flight.state);
    }
    recordTrails(f);
    if (UNDER_WAY.includes(f.flight.state) && performance.now() - state.tracksAt > TRACKS_EVERY_MS) loadTracks();
    if (state.scene && f.plan_version !== state.scene.plan_version && !state.loadingScene) {
      state.loadingScene = true;
      loadScene().finally(() => { state.loadingScene = false; });
    }
    if (state.scene) { updatePanels(f); drawDynamic(); }
  };
  // EventSource reconnects by itself after a stream ends; after a refusal (a daemon restarted with
  // another token, a proxy's error) it gives up: then try again every few seconds
  es.onerror = () => {
    if (es.readyState === EventSource.CLOSED) setTimeout(connect, 3000);
  };
}

function watchLiveness() {
  const live = $("#live");
  const age = performance.now() - state.lastFrameAt;
  const fresh = state.lastFrameAt > 0 && age < STALE_MS;
  live.dataset.live = fresh ? "yes" : "no";
  const hz = state.frames.length > 1 ? (state.frames.length - 1) / ((state.frames[state.frames.length - 1] - state.frames[0]) / 1000) : 0;
  live.textContent = fresh ? `live · ${hz.toFixed(0)} Hz` : state.lastFrameAt ? `no data for ${(age / 1000).toFixed(0)} s` : "connecting…";
}

// --- pan and zoom: a mouse wheel, one pointer dragging (mouse, finger, pen), two fingers pinching, buttons
function zoomAt(sx, sy, k) {
  if (!state.view) return;
  const [mx, my] = metres(sx, sy);
  state.view.s *= k;
  state.view.x0 = mx - (mx - state.view.x0) / k;
  state.view.y0 = my - (my - state.view.y0) / k;
  redraw();
}
function redraw() { drawStatic(); drawDynamic(); }

function installPanZoom() {
  const svg = $("#map");
  const local = ev => { const r = svg.getBoundingClientRect(); return [ev.clientX - r.left, ev.clientY - r.top]; };
  svg.addEventListener("wheel", ev => {
    ev.preventDefault();
    zoomAt(...local(ev), Math.exp(-ev.deltaY * 0.0015));
  }, { passive: false });
  const pointers = new Map();
  let pinch = null;
  // no pointer capture: a click on a vehicle's marker must still reach the marker
  svg.addEventListener("pointerdown", ev => {
    pointers.set(ev.pointerId, local(ev));
    svg.classList.add("dragging");
    if (pointers.size === 2) {
      const [a, b] = [...pointers.values()];
      pinch = Math.hypot(a[0] - b[0], a[1] - b[1]);
    }
  });
  const release = ev => {
    pointers.delete(ev.pointerId);
    pinch = null;
    if (!pointers.size) svg.classList.remove("dragging");
  };
  window.addEventListener("pointerup", release);
  window.addEventListener("pointercancel", release);
  svg.addEventListener("pointermove", ev => {
    if (!state.view) return;
    const [sx, sy] = local(ev);
    const [mx, my] = metres(sx, sy);
    $("#cursor-xy").textContent = `x ${mx.toFixed(2)} m  y ${my.toFixed(2)} m`;
    const before = pointers.get(ev.pointerId);
    if (!before) return;
    pointers.set(ev.pointerId, [sx, sy]);
    if (pointers.size === 2 && pinch) {
      const [a, b] = [...pointers.values()], d = Math.hypot(a[0] - b[0], a[1] - b[1]);
      if (d > 0) zoomAt((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, d / pinch);
      pinch = d;
      return;
    }
    state.view.x0 -= (sx - before[0]) / state.view.s;
    state.view.y0 += (sy - before[1]) / state.view.s;
    redraw();
  });
  svg.addEventListener("pointerleave", () => { $("#cursor-xy").textContent = ""; });
  svg.addEventListener("dblclick", () => { fitView(); redraw(); });
  const centre = () => { const r = plotRect(); return [r.x + r.w / 2, r.y + r.h / 2]; };
  $("#fit").addEventListener("click", () => { fitView(); redraw(); });
  $("#zoom-in").addEventListener("click", () => zoomAt(...centre(), 1.5));
  $("#zoom-out").addEventListener("click", () => zoomAt(...centre(), 1 / 1.5));
  // the map's own size, not only the window's: a toolbar that wraps onto another row, or a panel
  // that grows, changes it too (the still layers would be left drawn for the old size)
  new ResizeObserver(() => { fitView(); redraw(); }).observe(svg);
  // the key folds when the window becomes phone-narrow (it would cover the map) and opens again
  // when it becomes wide; in between it stays as the operator left it
  let narrow = window.innerWidth < NARROW_PX;
  window.addEventListener("resize", () => {
    const now = window.innerWidth < NARROW_PX;
    if (now !== narrow) $("#legend").open = !now;
    narrow = now;
  });
  $("#legend").addEventListener("toggle", () => { fitView(); redraw(); });
}

async function main() {
  // the token came in the address (?token=...): the daemon has set it as a cookie; do not leave it in view
  if (new URLSearchParams(location.search).has("token")) history.replaceState(null, "", location.pathname + location.hash);
  for (const b of document.querySelectorAll("#actions button")) {
    b.dataset.what = b.title;
    b.addEventListener("click", () => act(b.dataset.action, b));
  }
  if (window.innerWidth < NARROW_PX) $("#legend").open = false;  // on a phone the key would cover the map
  $("#show-lrcg").addEventListener("change", async () => {
    if ($("#show-lrcg").checked && !state.lrcg) {
      try { state.lrcg = (await api("GET", "/view/lrcg")).body; } catch (err) { log(`LRCG: ${err.message}`, "error"); }
    }
    drawLrcg();
  });
  $("#show-rings").addEventListener("change", drawDynamic);
  installPanZoom();
  try { await loadScene(); } catch (err) { log(`the daemon did not answer: ${err.message}`, "error"); }
  await loadTracks();
  connect();
  setInterval(watchLiveness, 250);
}

main();
