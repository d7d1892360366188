// lmplace explore: draws the native map, the uniqueness of every state and the layout on a
// canvas from the arrays the API returns (docs/explorer.md). No build step, no network beyond
// 127.0.0.1. Everything is drawn in the map frame (x right, y up), the rasters through their
// pose (origin and yaw), so coordinates under the cursor are map-frame metres.
"use strict";

const $ = (id) => document.getElementById(id);
const app = {
  map: null, state: null, heading: "mean", auto: false,
  view: { k: 10, cx: 0, cy: 0 }, // pixels per metre; the map-frame point at the stage centre
  W: 600, H: 400, redraws: 0, updates: 0, clickStart: null, lastClickMs: null,
  hoverCell: -1, hoverState: null, hoverConf: null, hoverSeq: 0, mouse: null,
  suggestions: [], selected: null, mounts: new Map(), layer: "uniqueness",
  queue: Promise.resolve(), pending: 0, drag: null,
};
window.lmplace = app; // tests read state, geometry and timings from here

// viridis, 9 stops (matplotlib's), interpolated into a 256-entry table
const VIRIDIS = [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
  [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]];
const LUT = new Uint8ClampedArray(256 * 3);
for (let i = 0; i < 256; i++) {
  const t = (i / 255) * (VIRIDIS.length - 1), k = Math.min(VIRIDIS.length - 2, Math.floor(t));
  const f = t - k;
  for (let c = 0; c < 3; c++) LUT[3 * i + c] = VIRIDIS[k][c] * (1 - f) + VIRIDIS[k + 1][c] * f;
}
const ORANGE = "#ff7f0e";

function decode(b64, Type) {
  const bin = atob(b64), bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new Type(bytes.buffer);
}

async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const res = await fetch(path, opts);
  const doc = await res.json();
  if (!res.ok) throw new Error(doc.error || `${res.status}`);
  return doc;
}

function message(text) { $("message").textContent = text || ""; }
function fmt(v, digits = 4) { return v === null || v === undefined ? "–" : v.toFixed(digits); }
const nextFrame = () => new Promise((resolve) => requestAnimationFrame(() => resolve()));

// -- frames: raster cells <-> map frame <-> stage pixels ---------------------------------
// a raster {rows, cols, resolution_m, origin_x_m, origin_y_m, yaw_rad}: local = R(-yaw)(p - o)
function localToMap(r, lx, ly) {
  const c = Math.cos(r.yaw_rad), s = Math.sin(r.yaw_rad);
  return [r.origin_x_m + c * lx - s * ly, r.origin_y_m + s * lx + c * ly];
}
function mapToLocal(r, x, y) {
  const c = Math.cos(r.yaw_rad), s = Math.sin(r.yaw_rad), dx = x - r.origin_x_m, dy = y - r.origin_y_m;
  return [c * dx + s * dy, -s * dx + c * dy];
}
function toScreen(x, y) {
  const v = app.view;
  return [v.k * (x - v.cx) + app.W / 2, app.H / 2 - v.k * (y - v.cy)];
}
function toMap(sx, sy) {
  const v = app.view;
  return [v.cx + (sx - app.W / 2) / v.k, v.cy - (sy - app.H / 2) / v.k];
}
app.toMap = toMap;
app.toScreen = toScreen;
// the canvas transform drawing a raster's image (one pixel per cell, top row first)
function rasterTransform(ctx, r) {
  const k = app.view.k, c = Math.cos(r.yaw_rad), s = Math.sin(r.yaw_rad), res = r.resolution_m;
  const [ox, oy] = [r.origin_x_m, r.origin_y_m], h = res * r.rows;
  ctx.setTransform(k * c * res, -k * s * res, k * s * res, k * c * res,
    k * (ox - s * h - app.view.cx) + app.W / 2, app.H / 2 - k * (oy + c * h - app.view.cy));
}
function cellCorners(cell) { // stage pixels of a working cell's corners
  const w = app.map, r = Math.floor(cell / w.cols), c = cell % w.cols, res = w.resolution_m;
  return [[c, r], [c + 1, r], [c + 1, r + 1], [c, r + 1]].map(([u, v]) =>
    toScreen(...localToMap(w, u * res, v * res)));
}
function cellCentre(cell) { // stage pixels of a working cell's centre
  const w = app.map, r = Math.floor(cell / w.cols), c = cell % w.cols, res = w.resolution_m;
  return toScreen(...localToMap(w, (c + 0.5) * res, (r + 0.5) * res));
}
app.cellCentre = cellCentre;
function cellAt(sx, sy) {
  const w = app.map, [lx, ly] = mapToLocal(w, ...toMap(sx, sy));
  const c = Math.floor(lx / w.resolution_m), r = Math.floor(ly / w.resolution_m);
  if (c < 0 || r < 0 || c >= w.cols || r >= w.rows) return -1;
  return r * w.cols + c;
}

function fitView() {
  const w = app.map, wm = w.cols * w.resolution_m, hm = w.rows * w.resolution_m;
  const pts = [[0, 0], [wm, 0], [0, hm], [wm, hm]].map(([a, b]) => localToMap(w, a, b));
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  app.view = { k: 0.96 * Math.min(app.W / (x1 - x0), app.H / (y1 - y0)),
    cx: (x0 + x1) / 2, cy: (y0 + y1) / 2 };
  app.fitK = app.view.k;
}

// -- set-up ------------------------------------------------------------------------------
function rasterCanvas(rows, cols, fill) { // fill(cell, rgba offset array) per raster cell
  const cv = document.createElement("canvas");
  cv.width = cols; cv.height = rows;
  const ctx = cv.getContext("2d"), img = ctx.createImageData(cols, rows);
  for (let r = 0; r < rows; r++) {
    for (let c = 0; c < cols; c++) fill(r * cols + c, img.data, 4 * ((rows - 1 - r) * cols + c));
  }
  ctx.putImageData(img, 0, 0);
  return cv;
}

function setupMap(map) {
  app.map = map;
  const n = map.rows * map.cols;
  map.kind = new Uint8Array(n); // 0 unknown, 1 wall, 2 free (has states)
  for (const c of decode(map.walls, Int32Array)) map.kind[c] = 1;
  map.stateCells = decode(map.state_cells, Int32Array);
  map.stateHeadings = decode(map.state_headings, Int32Array);
  map.statesOf = new Map();
  for (let i = 0; i < map.n_states; i++) {
    const c = map.stateCells[i];
    map.kind[c] = 2;
    if (!map.statesOf.has(c)) map.statesOf.set(c, []);
    map.statesOf.get(c).push(i);
  }
  map.siteAt = new Map();
  map.candidates.forEach((s, k) => map.siteAt.set(map.candidate_cells[k], s));
  map.existingAt = new Set(map.existing_cells);
  if (map.reflector) { // a landmark-only sensor: the reflector layer, shown first
    map.reflIndex = new Map();
    map.reflector.cells.forEach((c, k) => map.reflIndex.set(c, k));
    for (const el of document.querySelectorAll(".refl")) el.hidden = false;
    $("refl-k").textContent = String(map.reflector.min_visible);
    app.layer = "reflectors";
  }
  if (map.native) { // the native map under everything: walls dark, free white, unknown grey
    const nat = map.native, cells = decode(nat.cells, Int8Array);
    app.nativeCanvas = rasterCanvas(nat.rows, nat.cols, (cell, d, p) => {
      const v = cells[cell], g = v === 1 ? 20 : v === 0 ? 252 : 205;
      d[p] = d[p + 1] = g; d[p + 2] = v === 0 ? 252 : g + 6; d[p + 3] = 255;
    });
  }
  const sel = $("heading");
  for (let j = 0; j < map.n_theta; j++) {
    const o = document.createElement("option");
    o.value = String(j);
    o.textContent = `heading ${(360 * j / map.n_theta).toFixed(0)}°`;
    sel.appendChild(o);
  }
  app.W = Math.max(300, window.innerWidth - 360);
  app.H = Math.max(300, window.innerHeight - 120);
  for (const id of ["map", "overlay"]) { $(id).width = app.W; $(id).height = app.H; }
  $("stage").style.width = `${app.W}px`;
  $("stage").style.height = `${app.H}px`;
  fitView();
  $("source").textContent = map.source ? `— ${map.source}` : "";
  $("frame").textContent = map.yaw_rad ? `map frame (raster yaw ${map.yaw_rad.toFixed(3)} rad)` : "map frame";
  const bar = $("colorbar").getContext("2d");
  for (let x = 0; x < 200; x++) {
    const i = Math.round(255 * x / 199);
    bar.fillStyle = `rgb(${LUT[3 * i]},${LUT[3 * i + 1]},${LUT[3 * i + 2]})`;
    bar.fillRect(x, 0, 1, 10);
  }
}

// -- drawing -----------------------------------------------------------------------------
function cellValues() {
  const map = app.map, u = app.state.un, out = new Float64Array(map.rows * map.cols).fill(NaN);
  for (const [cell, states] of map.statesOf) {
    if (app.heading === "mean") {
      let s = 0;
      for (const i of states) s += u[i];
      out[cell] = s / states.length;
    } else {
      const i = states.find((k) => map.stateHeadings[k] === Number(app.heading));
      out[cell] = i === undefined ? NaN : u[i];
    }
  }
  return out;
}

// reflector layer colours: sees none, fewer than K, K or more but ambiguous, K or more unique
const REFL_RGB = { none: [185, 28, 28], few: [245, 158, 11], ambiguous: [192, 38, 211], ok: [22, 163, 74] };

function reflectorClass(k) { // what the reflector layer says of its k-th cell
  const r = app.state.reflector, seen = r.seen[k];
  if (seen === 0) return "none";
  if (seen < app.map.reflector.min_visible) return "few";
  return r.ambiguous[k] ? "ambiguous" : "ok";
}

function buildReflectorLayer() { // per working cell: reflectors seen / ambiguity
  const map = app.map, hasNative = Boolean(app.nativeCanvas);
  app.uniqCanvas = rasterCanvas(map.rows, map.cols, (cell, d, p) => {
    let rgb = null;
    const k = map.reflIndex.get(cell);
    if (k !== undefined) rgb = REFL_RGB[reflectorClass(k)];
    else if (!hasNative && map.kind[cell] === 1) rgb = [16, 16, 20];
    if (rgb) { d[p] = rgb[0]; d[p + 1] = rgb[1]; d[p + 2] = rgb[2]; d[p + 3] = hasNative ? 200 : 255; }
  });
}

function buildUniquenessLayer() { // per working cell: U_n in viridis over free cells
  if (app.layer === "reflectors" && app.state.reflector) { buildReflectorLayer(); return; }
  const map = app.map, v = cellValues(), hasNative = Boolean(app.nativeCanvas);
  app.uniqCanvas = rasterCanvas(map.rows, map.cols, (cell, d, p) => {
    let rgb = null, a = 255;
    if (map.kind[cell] === 2 && Number.isFinite(v[cell])) {
      const i = 3 * Math.max(0, Math.min(255, Math.round(255 * v[cell])));
      rgb = [LUT[i], LUT[i + 1], LUT[i + 2]]; a = hasNative ? 225 : 255;
    } else if (!hasNative) {
      rgb = map.kind[cell] === 1 ? (map.siteAt.has(cell) ? [70, 70, 78] : [16, 16, 20]) : [217, 226, 236];
    }
    if (rgb) { d[p] = rgb[0]; d[p + 1] = rgb[1]; d[p + 2] = rgb[2]; d[p + 3] = a; }
  });
}

function niceLength(target) {
  const k = Math.pow(10, Math.floor(Math.log10(target)));
  for (const m of [5, 2, 1]) if (m * k <= target) return m * k;
  return k;
}

function drawScaleBar(ctx) {
  const len = niceLength(120 / app.view.k), px = len * app.view.k, x = 14, y = app.H - 16;
  ctx.fillStyle = "rgba(255,255,255,0.85)";
  ctx.fillRect(x - 6, y - 22, px + 12, 30);
  ctx.fillStyle = "#111"; ctx.fillRect(x, y - 4, px / 2, 6);
  ctx.strokeStyle = "#111"; ctx.lineWidth = 1; ctx.strokeRect(x + px / 2, y - 4, px / 2, 6);
  ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  const label = `${len >= 1 ? len : len.toPrecision(1)} m`;
  ctx.fillText(label, x + px / 2, y - 6);
  $("scalebar").textContent = label; $("scalebar").dataset.metres = String(len);
  $("scalebar").dataset.pixels = String(px);
  // the map frame's +y is up: an arrow at the top right
  const ax = app.W - 24, ay = 40;
  ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(ax, ay - 24); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(ax, ay - 28); ctx.lineTo(ax - 5, ay - 18); ctx.lineTo(ax + 5, ay - 18);
  ctx.closePath(); ctx.fill();
  ctx.textBaseline = "top"; ctx.fillText("+y", ax, ay + 2);
}

function polygon(ctx, pts) {
  ctx.beginPath(); ctx.moveTo(...pts[0]);
  for (const p of pts.slice(1)) ctx.lineTo(...p);
  ctx.closePath();
}

function drawMap() {
  const map = app.map, st = app.state, ctx = $("map").getContext("2d");
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#e9edf1"; ctx.fillRect(0, 0, app.W, app.H);
  ctx.imageSmoothingEnabled = false;
  if (app.nativeCanvas) { rasterTransform(ctx, map.native); ctx.drawImage(app.nativeCanvas, 0, 0); }
  rasterTransform(ctx, map); ctx.drawImage(app.uniqCanvas, 0, 0);
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  const s = map.resolution_m * app.view.k; // a working cell, in pixels
  // candidate sites: small light dots; existing landmarks: blue outlines
  ctx.fillStyle = "#8fa3b8";
  const dot = Math.max(2, Math.min(6, s / 5));
  for (const cell of map.candidate_cells) {
    if (st.cellOfLandmark.has(cell)) continue;
    const [x, y] = cellCentre(cell);
    ctx.fillRect(x - dot / 2, y - dot / 2, dot, dot);
  }
  ctx.strokeStyle = "#1f77b4"; ctx.lineWidth = 2;
  for (const cell of map.existing_cells) { polygon(ctx, cellCorners(cell)); ctx.stroke(); }
  ctx.strokeStyle = "#e11d48"; ctx.lineWidth = 2; // suggestions: rings
  for (const sug of app.suggestions) {
    const [x, y] = cellCentre(sug.cell);
    ctx.beginPath(); ctx.arc(x, y, Math.max(6, s * 0.9), 0, 2 * Math.PI); ctx.stroke();
  }
  // landmarks: orange cells with their number
  ctx.font = `bold ${Math.max(10, Math.min(18, Math.round(s * 0.9)))}px system-ui, sans-serif`;
  ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  for (const lm of st.landmarks) {
    ctx.fillStyle = ORANGE; ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
    polygon(ctx, cellCorners(lm.cell)); ctx.fill(); ctx.stroke();
    const [x, y] = cellCentre(lm.cell);
    ctx.fillStyle = "#fff"; ctx.lineWidth = 3;
    ctx.strokeText(String(lm.number), x, y - s / 2); ctx.fillText(String(lm.number), x, y - s / 2);
  }
  const sel = app.selected !== null && app.mounts.get(app.selected);
  if (sel && sel.mount) drawMount(ctx, sel);
  drawScaleBar(ctx);
}

function drawMount(ctx, doc) { // the stripe (orange, outlined) and the wall's normal (blue)
  const m = doc.mount, [a, b] = doc.stripe.map(([x, y]) => toScreen(x, y));
  ctx.lineCap = "butt";
  ctx.strokeStyle = "#000"; ctx.lineWidth = 7; ctx.beginPath(); ctx.moveTo(...a); ctx.lineTo(...b); ctx.stroke();
  ctx.strokeStyle = "#ffd166"; ctx.lineWidth = 4; ctx.beginPath(); ctx.moveTo(...a); ctx.lineTo(...b); ctx.stroke();
  const p = toScreen(m.x, m.y), q = toScreen(m.x + 0.6 * m.normal[0], m.y + 0.6 * m.normal[1]);
  ctx.strokeStyle = "#1f77b4"; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(...p); ctx.lineTo(...q); ctx.stroke();
  ctx.fillStyle = "#1f77b4"; ctx.beginPath(); ctx.arc(q[0], q[1], 3, 0, 2 * Math.PI); ctx.fill();
}

function drawHistogram() {
  const u = app.state.un, ctx = $("histogram").getContext("2d"), w = 280, h = 90, bins = 20;
  const counts = new Array(bins).fill(0);
  for (const v of u) counts[Math.min(bins - 1, Math.floor(v * bins))]++;
  const top = Math.max(...counts, 1);
  ctx.clearRect(0, 0, w, h);
  for (let b = 0; b < bins; b++) {
    const i = 3 * Math.round(255 * (b + 0.5) / bins);
    ctx.fillStyle = `rgb(${LUT[i]},${LUT[i + 1]},${LUT[i + 2]})`;
    const bh = (h - 12) * counts[b] / top;
    ctx.fillRect(b * w / bins + 1, h - 12 - bh, w / bins - 2, bh);
  }
  ctx.fillStyle = "#52606d"; ctx.font = "10px system-ui"; ctx.textBaseline = "bottom";
  ctx.textAlign = "left"; ctx.fillText("0", 0, h);
  ctx.textAlign = "right"; ctx.fillText("U_n = 1", w, h);
}

function redraw() { drawMap(); drawOverlay(); }

function applyState(doc) {
  doc.un = decode(doc.u_n, Float64Array);
  doc.cellOfLandmark = new Map();
  doc.landmarks.forEach((lm, k) => {
    lm.cell = doc.landmark_cells[k];
    doc.cellOfLandmark.set(lm.cell, lm);
  });
  if (app.state && app.state.version !== doc.version) app.suggestions = [];
  app.state = doc;
  if (app.selected !== null && !doc.landmarks.some((lm) => lm.site === app.selected)) app.selected = null;
  $("count").textContent = String(doc.landmarks.length + app.map.existing.length);
  $("avg").textContent = fmt(doc.average, 4); $("avg").dataset.value = String(doc.average);
  $("min").textContent = fmt(doc.minimum, 4); $("min").dataset.value = String(doc.minimum);
  if (doc.reflector) {
    const r = doc.reflector;
    $("covered").textContent = `${(100 * r.covered_share).toFixed(1)} % (${r.n_covered} of ${r.n_places})`;
    $("covered").dataset.value = String(r.covered_share);
    $("ambiguous").textContent = String(r.n_ambiguous);
    $("ambiguous").dataset.value = String(r.n_ambiguous);
    renderWorst(r);
  }
  $("undo").disabled = !doc.can_undo || app.auto;
  $("redo").disabled = !doc.can_redo || app.auto;
  renderSuggestions();
  renderLandmarks();
  buildUniquenessLayer();
  drawHistogram();
  redraw();
  app.hoverState = app.hoverConf = null; // U_n changed: the hover is refreshed (afterChange)
}

// Every change ends here: the hover panel refreshed for the cell under the cursor, the new
// picture on screen, then the page's own event, which tests (and other scripts) wait on.
async function afterChange(reason, error) {
  await refreshHover();
  await nextFrame();
  app.redraws += 1;
  if (app.clickStart !== null) {
    app.lastClickMs = performance.now() - app.clickStart;
    app.clickStart = null;
    $("status").textContent = `redrawn ${app.lastClickMs.toFixed(0)} ms after the click ` +
      `(engine ${(1000 * app.state.engine_seconds).toFixed(1)} ms)`;
  }
  app.updates += 1;
  document.body.dataset.redrawn = String(app.redraws);
  document.body.dataset.version = String(app.state.version);
  document.body.dataset.pending = String(app.pending);
  document.dispatchEvent(new CustomEvent("lmplace:updated", { detail: {
    reason, version: app.state.version, pending: app.pending, updates: app.updates,
    landmarks: app.state.landmarks.map((lm) => lm.site), error: error ? error.message : null,
  } }));
}

// Changes run one after another in the order they were asked for (clicks are never dropped);
// each decides what to do when its turn comes, from the state the previous ones left.
function enqueue(reason, task) {
  app.pending += 1;
  document.body.dataset.pending = String(app.pending);
  const run = async () => {
    let error = null;
    message("");
    try { await task(); } catch (e) { error = e; message(e.message); app.clickStart = null; }
    app.pending -= 1;
    await afterChange(reason, error);
  };
  app.queue = app.queue.then(run, run);
  return app.queue;
}

// -- hover: U_n, confusions, landmarks and their mounts ----------------------------------
function drawOverlay(conf = app.hoverConf) {
  const ctx = $("overlay").getContext("2d");
  ctx.clearRect(0, 0, app.W, app.H);
  if (!conf || app.hoverState !== conf.state) return;
  const s = app.map.resolution_m * app.view.k;
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 2;
  polygon(ctx, cellCorners(app.map.stateCells[conf.state])); ctx.stroke();
  const from = cellCentre(app.map.stateCells[conf.state]);
  const best = conf.confused_with.length ? conf.confused_with[0].share : 1;
  for (const c of conf.confused_with) {
    const to = cellCentre(app.map.stateCells[c.state]);
    ctx.strokeStyle = ctx.fillStyle = `rgba(225,29,72,${0.35 + 0.65 * c.share / best})`;
    ctx.lineWidth = 1 + 4 * c.share;
    const dx = to[0] - from[0], dy = to[1] - from[1], len = Math.hypot(dx, dy);
    if (len < 1) { ctx.beginPath(); ctx.arc(from[0], from[1], Math.max(5, s * 0.7), 0, 2 * Math.PI); ctx.stroke(); continue; }
    const ux = dx / len, uy = dy / len, head = Math.max(6, Math.min(16, s * 0.8));
    ctx.beginPath(); ctx.moveTo(from[0], from[1]); ctx.lineTo(to[0] - ux * head * 0.6, to[1] - uy * head * 0.6); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(to[0], to[1]);
    ctx.lineTo(to[0] - ux * head - uy * head * 0.45, to[1] - uy * head + ux * head * 0.45);
    ctx.lineTo(to[0] - ux * head + uy * head * 0.45, to[1] - uy * head - ux * head * 0.45);
    ctx.closePath(); ctx.fill();
  }
}

async function mountOf(site) {
  if (!app.mounts.has(site)) app.mounts.set(site, await api("GET", `/api/mount?site=${site}`));
  return app.mounts.get(site);
}

function mountHtml(doc) {
  const m = doc.mount;
  if (!m) return "<div>no mount point: no wall face seen on the native map (clutter)</div>";
  const ends = doc.ends ? doc.ends.map((e) => `${e.side} ${e.distance_m.toFixed(2)} m to ${e.kind}`).join(", ")
    : "not on a wall face of the native map";
  return `<div>mount point <b class="mount-xy">(${m.x.toFixed(3)}, ${m.y.toFixed(3)})</b> m, ` +
    `wall faces yaw ${m.yaw_deg.toFixed(1)}°</div>` +
    `<div>stripe <b class="stripe-size">${m.width_m.toFixed(2)} m × ${m.stripe_height_m.toFixed(2)} m</b>` +
    ` at ${m.height_m.toFixed(2)} m; ${m.beams} beams see it</div>` +
    `<div>along the wall (facing it): ${ends}</div>`;
}

async function showReflector(cell) { // the reflector layer's hover: what the place sees, why
  const seq = ++app.hoverSeq;
  let doc;
  try { doc = await api("GET", `/api/reflector?cell=${cell}`); } catch (e) { return; }
  if (seq !== app.hoverSeq) return; // a newer hover won
  const notSeen = Object.entries(doc.not_seen).map(([why, n]) => `${n} ${why}`).join(", ");
  $("hover").innerHTML =
    `<div>place (${doc.x.toFixed(2)}, ${doc.y.toFixed(2)}) m</div>` +
    `<div>sees <b id="hover-seen">${doc.seen}</b> of the layout's reflectors (needs ` +
    `${doc.min_visible}): <b id="hover-covered">${doc.covered ? "covered" : "not covered"}</b>` +
    (doc.gdop === null ? ", no fix geometry" : `, GDOP ${doc.gdop.toFixed(2)}`) + "</div>" +
    `<div>constellation U<sub>n</sub> <b id="hover-refl-un">${doc.u_n.toFixed(4)}</b>: ` +
    `<b id="hover-ambiguous">${doc.ambiguous ? "ambiguous" : "unique"}</b> (worst heading)</div>` +
    `<div id="hover-why">${notSeen ? `not seen: ${notSeen}` : "every reflector of the layout is seen"}</div>`;
}

async function showConfusions(state) {
  const seq = ++app.hoverSeq;
  let conf;
  try { conf = await api("GET", `/api/confusions?state=${state}`); } catch (e) { return; }
  if (seq !== app.hoverSeq) return; // a newer hover won
  app.hoverConf = conf;
  const rows = conf.confused_with.map((c) =>
    `<tr><td>(${c.x.toFixed(2)}, ${c.y.toFixed(2)}) ${c.heading_deg.toFixed(0)}°</td>` +
    `<td>${(100 * c.share).toFixed(1)} %</td></tr>`).join("");
  $("hover").innerHTML =
    `<div>state ${conf.state}: (${conf.x.toFixed(2)}, ${conf.y.toFixed(2)}) m, ` +
    `${conf.heading_deg.toFixed(0)}°</div>` +
    `<div>U<sub>n</sub> = <b id="hover-un">${conf.u_n.toFixed(4)}</b> ` +
    `(posterior of the true state ${(100 * conf.self_share).toFixed(1)} %, ` +
    `${conf.pairs} surviving pairs)</div>` +
    (rows ? `<div>confused with (posterior share; ${conf.n_confusers} states above ` +
      `0.01 %, the most likely ${conf.confused_with.length} drawn):</div><table>${rows}</table>`
      : "<div>confused with no other state</div>");
  drawOverlay(conf);
}

// The hover panel for the cell under the cursor, from the current state (after every change).
async function refreshHover() {
  const cell = app.hoverCell, map = app.map;
  if (!app.state || cell < 0) return;
  const states = map.statesOf.get(cell);
  if (!states) {
    const seq = ++app.hoverSeq;
    app.hoverState = app.hoverConf = null; drawOverlay();
    const lm = app.state.cellOfLandmark.get(cell);
    const hover = $("hover");
    if (lm) {
      hover.innerHTML = `<div id="hover-what">landmark ${lm.number} (site ${lm.site}): click to remove</div>`;
      let doc;
      try { doc = await mountOf(lm.site); } catch (e) { return; }
      if (seq === app.hoverSeq) hover.insertAdjacentHTML("beforeend", mountHtml(doc));
    } else if (map.existingAt.has(cell)) hover.innerHTML = '<div id="hover-what">existing landmark (kept)</div>';
    else if (map.siteAt.has(cell)) hover.innerHTML = `<div id="hover-what">candidate site ${map.siteAt.get(cell)}: click to add a landmark</div>`;
    else hover.innerHTML = '<div id="hover-what" class="muted">no state, no candidate site here</div>';
    return;
  }
  if (app.layer === "reflectors" && map.reflIndex && map.reflIndex.has(cell)) {
    app.hoverState = app.hoverConf = null; drawOverlay();
    await showReflector(cell);
    return;
  }
  let state;
  if (app.heading === "mean") { // the most ambiguous heading of the cell
    state = states.reduce((a, b) => (app.state.un[b] < app.state.un[a] ? b : a));
  } else {
    state = states.find((k) => map.stateHeadings[k] === Number(app.heading));
  }
  if (state === undefined) return;
  if (state === app.hoverState && app.hoverConf && app.hoverConf.state === state) return;
  app.hoverState = state;
  await showConfusions(state);
}

function onMove(ev) {
  if (!app.state) return;
  app.mouse = [ev.offsetX, ev.offsetY];
  if (app.drag) {
    const dx = ev.offsetX - app.drag.x, dy = ev.offsetY - app.drag.y;
    if (!app.drag.moved && Math.hypot(dx, dy) < 4) return;
    app.drag.moved = true;
    app.view.cx = app.drag.cx - dx / app.view.k; app.view.cy = app.drag.cy + dy / app.view.k;
    redraw();
  }
  const [x, y] = toMap(ev.offsetX, ev.offsetY);
  $("coords").textContent = `x ${x.toFixed(2)} m, y ${y.toFixed(2)} m`;
  $("coords").dataset.x = String(x); $("coords").dataset.y = String(y);
  const cell = cellAt(ev.offsetX, ev.offsetY);
  if (cell === app.hoverCell) return;
  app.hoverCell = cell;
  refreshHover();
}

function zoomAt(sx, sy, factor) {
  const [x, y] = toMap(sx, sy), v = app.view;
  v.k = Math.max(app.fitK / 4, Math.min(app.fitK * 64, v.k * factor));
  v.cx = x - (sx - app.W / 2) / v.k; v.cy = y + (sy - app.H / 2) / v.k;
  redraw();
}

// -- actions -----------------------------------------------------------------------------
function onClick(ev) {
  if (app.drag && app.drag.moved) return; // the end of a pan, not a click
  if (!app.state || app.auto) return;
  const cell = cellAt(ev.offsetX, ev.offsetY);
  if (!app.state.cellOfLandmark.has(cell) && !app.map.siteAt.has(cell)) return;
  if (app.clickStart === null) app.clickStart = performance.now();
  enqueue("click", async () => { // add or remove: decided now, on the state left before it
    const lm = app.state.cellOfLandmark.get(cell), site = app.map.siteAt.get(cell);
    if (lm !== undefined) applyState(await api("DELETE", `/api/landmarks/${lm.site}`));
    else if (site !== undefined) applyState(await api("POST", "/api/landmarks", { site }));
  });
}

function renderWorst(r) { // the reflector layer's worst places and why they fail, as place prints them
  const ol = $("refl-worst");
  ol.innerHTML = "";
  $("refl-uncovered").textContent = String(r.n_uncovered);
  for (const w of r.worst) {
    const li = document.createElement("li");
    li.textContent = w.why;
    li.dataset.cell = String(w.cell);
    ol.appendChild(li);
  }
}

function renderSuggestions() {
  const ol = $("suggestions");
  ol.innerHTML = "";
  for (const s of app.suggestions) {
    const li = document.createElement("li");
    li.textContent = `site ${s.site} (${s.x.toFixed(2)}, ${s.y.toFixed(2)}): ` + (s.reach !== undefined
      ? `seen by ${s.places} places below ${app.map.reflector.min_visible}, brings ${s.reach} to it` +
        (s.value !== null ? ` (tie: objective ${fmt(s.value, 5)})` : "")
      : `gain ${s.gain >= 0 ? "+" : ""}${s.gain.toFixed(5)}`);
    li.dataset.site = String(s.site);
    li.onclick = () => enqueue("suggestion", async () => applyState(await api("POST", "/api/landmarks", { site: s.site })));
    ol.appendChild(li);
  }
}

function renderLandmarks() {
  const ol = $("landmarks");
  ol.innerHTML = "";
  for (const lm of app.state.landmarks) {
    const li = document.createElement("li");
    li.textContent = `site ${lm.site} (${lm.x.toFixed(2)}, ${lm.y.toFixed(2)})`;
    li.dataset.site = String(lm.site);
    if (lm.site === app.selected) li.className = "selected";
    li.onclick = () => enqueue("select", async () => select(lm.site));
    ol.appendChild(li);
  }
  if (app.selected === null) $("selected").innerHTML = "";
}

async function select(site) {
  const doc = await mountOf(site);
  app.selected = site;
  const lm = app.state.landmarks.find((l) => l.site === site);
  $("selected").innerHTML = `<div><b>landmark ${lm.number}</b> (site ${site})</div>` + mountHtml(doc);
  $("selected").dataset.site = String(site);
  renderLandmarks();
  redraw();
}

// in the reflector layer Suggest and Auto go by the coverage rule, in the U_n layer by uniqueness
function objectiveOfLayer() { return app.layer === "reflectors" ? "coverage" : "uniqueness"; }

async function suggest() {
  $("progress").textContent = "evaluating every candidate…";
  const doc = await api("POST", "/api/suggest", { objective: objectiveOfLayer() });
  const cellOf = new Map(app.map.candidates.map((s, k) => [s, app.map.candidate_cells[k]]));
  app.suggestions = doc.candidates.map((c) => ({ ...c, cell: cellOf.get(c.site) }));
  $("progress").textContent = `suggestions in ${(1000 * doc.seconds).toFixed(0)} ms` +
    (doc.objective === "coverage" ? ` (coverage: ${doc.candidates.length ? "most places below " +
      doc.min_visible + " first" : "no reflector covers more places"})` : "");
  $("suggestions").dataset.objective = doc.objective;
  renderSuggestions();
  redraw();
}

function setAuto(running) {
  app.auto = running;
  for (const id of ["suggest", "auto", "export", "undo", "redo"]) $(id).disabled = running;
  $("stop").disabled = !running;
  if (!running && app.state) { $("undo").disabled = !app.state.can_undo; $("redo").disabled = !app.state.can_redo; }
}

async function pollAuto() { // Auto's picks drawn as they come; resolves when Auto has stopped
  for (;;) {
    const job = await api("GET", "/api/auto");
    $("progress").textContent = job.running
      ? `Auto: ${job.picks} picks, ${job.mode === "coverage" ? "covered share" : "objective"} ${fmt(job.objective)} (${job.seconds.toFixed(1)} s)`
      : `Auto ${job.stopped_by === "rule" ? "stopped by the rule" : job.stopped_by === "user" ? "stopped" : "failed"}` +
        ` after ${job.picks} picks (${job.seconds.toFixed(1)} s)` + (job.error ? `: ${job.error}` : "");
    if (!job.running) break;
    if (job.version !== app.state.version) { applyState(await api("GET", "/api/state")); await afterChange("auto"); }
    await new Promise((resolve) => setTimeout(resolve, 300)); // the poll period, not a wait on a result
  }
  setAuto(false);
  applyState(await api("GET", "/api/state"));
}

async function auto() {
  await api("POST", "/api/auto", { objective: objectiveOfLayer() });
  setAuto(true);
  await pollAuto();
}

async function exportLayout() {
  const doc = await api("POST", "/api/export");
  $("exported").textContent = `Export: wrote ${doc.files.join(" and ")}`;
  $("exported").dataset.files = JSON.stringify(doc.files);
}

async function poll() { // other pages may change the layout: follow them
  if (app.pending > 0 || app.auto || !app.state) return;
  let v;
  try { v = await api("GET", "/api/version"); } catch (e) { return; } // the server went away
  if (app.pending > 0 || app.auto) return;
  if (v.auto.running) { setAuto(true); enqueue("auto", pollAuto); return; }
  if (v.version !== app.state.version) enqueue("poll", async () => applyState(await api("GET", "/api/state")));
}

async function main() {
  setupMap(await api("GET", "/api/map"));
  const ov = $("overlay");
  ov.addEventListener("mousemove", onMove);
  ov.addEventListener("mouseleave", () => {
    app.hoverCell = -1; app.hoverState = app.hoverConf = null; app.drag = null; drawOverlay();
  });
  ov.addEventListener("mousedown", (e) => {
    app.drag = { x: e.offsetX, y: e.offsetY, cx: app.view.cx, cy: app.view.cy, moved: false };
  });
  ov.addEventListener("click", (e) => { onClick(e); app.drag = null; });
  ov.addEventListener("wheel", (e) => { e.preventDefault(); zoomAt(e.offsetX, e.offsetY, Math.exp(-0.0015 * e.deltaY)); },
    { passive: false });
  $("zoom-in").onclick = () => zoomAt(app.W / 2, app.H / 2, 1.5);
  $("zoom-out").onclick = () => zoomAt(app.W / 2, app.H / 2, 1 / 1.5);
  $("zoom-fit").onclick = () => { fitView(); redraw(); };
  $("heading").addEventListener("change", (e) => {
    app.heading = e.target.value;
    enqueue("heading", async () => { buildUniquenessLayer(); app.hoverState = null; redraw(); });
  });
  $("layer").addEventListener("change", (e) => {
    app.layer = e.target.value;
    enqueue("layer", async () => { buildUniquenessLayer(); app.hoverState = app.hoverConf = null; redraw(); });
  });
  $("suggest").onclick = () => enqueue("suggest", suggest);
  $("auto").onclick = () => enqueue("auto", auto);
  $("stop").onclick = () => api("POST", "/api/auto/stop").catch((e) => message(e.message));
  $("undo").onclick = () => enqueue("undo", async () => applyState(await api("POST", "/api/undo")));
  $("redo").onclick = () => enqueue("redo", async () => applyState(await api("POST", "/api/redo")));
  $("export").onclick = () => enqueue("export", exportLayout);
  document.addEventListener("keydown", (e) => {
    if (!(e.ctrlKey || e.metaKey)) return;
    if (e.key === "z" && !$("undo").disabled) $("undo").click();
    if (e.key === "y" && !$("redo").disabled) $("redo").click();
  });
  await enqueue("load", async () => applyState(await api("GET", "/api/state")));
  setInterval(poll, 1500);
}

main().catch((e) => message(`could not start: ${e.message}`));
