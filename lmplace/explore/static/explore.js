// lmplace explore: draws the map and the uniqueness of every state on a canvas from the arrays
// the API returns (docs/explorer.md). No build step, no network beyond 127.0.0.1.
"use strict";

const $ = (id) => document.getElementById(id);
const app = {
  map: null, state: null, scale: 8, heading: "mean", busy: false, auto: false,
  redraws: 0, clickStart: null, lastClickMs: null, hoverState: null, hoverConf: null, hoverSeq: 0,
  suggestions: [],
};
window.lmplace = app; // tests read timings and geometry from here

// viridis, 9 stops (matplotlib's), interpolated into a 256-entry table
const VIRIDIS = [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
  [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]];
const LUT = new Uint8ClampedArray(256 * 3);
for (let i = 0; i < 256; i++) {
  const t = (i / 255) * (VIRIDIS.length - 1), k = Math.min(VIRIDIS.length - 2, Math.floor(t));
  const f = t - k;
  for (let c = 0; c < 3; c++) LUT[3 * i + c] = VIRIDIS[k][c] * (1 - f) + VIRIDIS[k + 1][c] * f;
}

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

// -- geometry ---------------------------------------------------------------------------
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
  const sel = $("heading");
  for (let j = 0; j < map.n_theta; j++) {
    const o = document.createElement("option");
    o.value = String(j);
    o.textContent = `heading ${(360 * j / map.n_theta).toFixed(0)}°`;
    sel.appendChild(o);
  }
  const maxW = Math.max(300, window.innerWidth - 360), maxH = Math.max(300, window.innerHeight - 120);
  app.scale = Math.max(2, Math.min(24, Math.floor(Math.min(maxW / map.cols, maxH / map.rows))));
  for (const id of ["map", "overlay"]) {
    $(id).width = map.cols * app.scale;
    $(id).height = map.rows * app.scale;
  }
  $("stage").style.width = `${map.cols * app.scale}px`;
  $("stage").style.height = `${map.rows * app.scale}px`;
  $("source").textContent = map.source ? `— ${map.source}` : "";
  const bar = $("colorbar").getContext("2d");
  for (let x = 0; x < 200; x++) {
    const i = Math.round(255 * x / 199);
    bar.fillStyle = `rgb(${LUT[3 * i]},${LUT[3 * i + 1]},${LUT[3 * i + 2]})`;
    bar.fillRect(x, 0, 1, 10);
  }
}

// cell <-> canvas pixel (row 0 is the bottom row of the raster)
function cellCentre(cell) {
  const r = Math.floor(cell / app.map.cols), c = cell % app.map.cols;
  return [(c + 0.5) * app.scale, (app.map.rows - 1 - r + 0.5) * app.scale];
}
app.cellCentre = cellCentre;
function cellAt(px, py) {
  const c = Math.floor(px / app.scale), r = app.map.rows - 1 - Math.floor(py / app.scale);
  if (c < 0 || r < 0 || c >= app.map.cols || r >= app.map.rows) return -1;
  return r * app.map.cols + c;
}

// -- drawing ----------------------------------------------------------------------------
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

function drawMap() {
  const map = app.map, st = app.state, ctx = $("map").getContext("2d");
  const img = new ImageData(map.cols, map.rows), v = cellValues();
  for (let r = 0; r < map.rows; r++) {
    for (let c = 0; c < map.cols; c++) {
      const cell = r * map.cols + c, p = 4 * ((map.rows - 1 - r) * map.cols + c);
      let rgb;
      if (map.kind[cell] === 1) rgb = map.siteAt.has(cell) ? [70, 70, 78] : [16, 16, 20];
      else if (map.kind[cell] === 2 && Number.isFinite(v[cell])) {
        const i = 3 * Math.max(0, Math.min(255, Math.round(255 * v[cell])));
        rgb = [LUT[i], LUT[i + 1], LUT[i + 2]];
      } else rgb = [217, 226, 236];
      img.data[p] = rgb[0]; img.data[p + 1] = rgb[1]; img.data[p + 2] = rgb[2];
      img.data[p + 3] = 255;
    }
  }
  const tmp = document.createElement("canvas");
  tmp.width = map.cols; tmp.height = map.rows;
  tmp.getContext("2d").putImageData(img, 0, 0);
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(tmp, 0, 0, map.cols * app.scale, map.rows * app.scale);
  const s = app.scale;
  // candidate sites: small light dots; existing landmarks: blue outlines
  ctx.fillStyle = "#c9d3dd";
  const dot = Math.max(1, s / 5);
  for (const cell of map.candidate_cells) {
    if (st.cellOfLandmark.has(cell)) continue;
    const [x, y] = cellCentre(cell);
    ctx.fillRect(x - dot / 2, y - dot / 2, dot, dot);
  }
  ctx.strokeStyle = "#1f77b4"; ctx.lineWidth = 2;
  for (const cell of map.existing_cells) {
    const [x, y] = cellCentre(cell);
    ctx.strokeRect(x - s / 2 + 1, y - s / 2 + 1, s - 2, s - 2);
  }
  // suggestions: rings
  ctx.strokeStyle = "#e11d48"; ctx.lineWidth = 2;
  for (const sug of app.suggestions) {
    const [x, y] = cellCentre(sug.cell);
    ctx.beginPath(); ctx.arc(x, y, s * 0.9, 0, 2 * Math.PI); ctx.stroke();
  }
  // landmarks: orange squares with their number
  ctx.font = `bold ${Math.max(9, Math.round(s * 0.9))}px system-ui, sans-serif`;
  ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  for (const lm of st.landmarks) {
    const [x, y] = cellCentre(lm.cell);
    ctx.fillStyle = "#ff7f0e"; ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
    ctx.fillRect(x - s / 2, y - s / 2, s, s); ctx.strokeRect(x - s / 2, y - s / 2, s, s);
    ctx.fillStyle = "#fff"; ctx.strokeStyle = "#000"; ctx.lineWidth = 3;
    ctx.strokeText(String(lm.number), x, y - s / 2); ctx.fillText(String(lm.number), x, y - s / 2);
  }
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

function redraw() {
  drawMap();
  drawHistogram();
  drawOverlay();
  requestAnimationFrame(() => {
    app.redraws += 1;
    if (app.clickStart !== null) {
      app.lastClickMs = performance.now() - app.clickStart;
      app.clickStart = null;
      $("status").textContent = `redrawn ${app.lastClickMs.toFixed(0)} ms after the click ` +
        `(engine ${(1000 * app.state.engine_seconds).toFixed(1)} ms)`;
    }
    document.body.dataset.redrawn = String(app.redraws);
  });
}

function applyState(doc) {
  doc.un = decode(doc.u_n, Float64Array);
  doc.cellOfLandmark = new Map();
  doc.landmarks.forEach((lm, k) => {
    lm.cell = doc.landmark_cells[k];
    doc.cellOfLandmark.set(lm.cell, lm);
  });
  if (app.state && app.state.version !== doc.version) app.suggestions = [];
  app.state = doc;
  $("count").textContent = String(doc.landmarks.length + app.map.existing.length);
  $("avg").textContent = fmt(doc.average, 4); $("avg").dataset.value = String(doc.average);
  $("min").textContent = fmt(doc.minimum, 4); $("min").dataset.value = String(doc.minimum);
  $("undo").disabled = !doc.can_undo || app.auto;
  $("redo").disabled = !doc.can_redo || app.auto;
  renderSuggestions();
  redraw();
  if (app.hoverState !== null) showConfusions(app.hoverState);
}

// -- hover: U_n and confusions ----------------------------------------------------------
function drawOverlay(conf = app.hoverConf) {
  const ctx = $("overlay").getContext("2d"), s = app.scale;
  ctx.clearRect(0, 0, $("overlay").width, $("overlay").height);
  if (!conf || app.hoverState !== conf.state) return;
  const from = cellCentre(app.map.stateCells[conf.state]);
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 2;
  ctx.strokeRect(from[0] - s / 2, from[1] - s / 2, s, s);
  const best = conf.confused_with.length ? conf.confused_with[0].share : 1;
  for (const c of conf.confused_with) {
    const to = cellCentre(app.map.stateCells[c.state]);
    ctx.strokeStyle = ctx.fillStyle = `rgba(225,29,72,${0.35 + 0.65 * c.share / best})`;
    ctx.lineWidth = 1 + 4 * c.share;
    const dx = to[0] - from[0], dy = to[1] - from[1], len = Math.hypot(dx, dy);
    if (len < 1) { ctx.beginPath(); ctx.arc(from[0], from[1], s * 0.7, 0, 2 * Math.PI); ctx.stroke(); continue; }
    const ux = dx / len, uy = dy / len, head = Math.max(6, s * 0.8);
    ctx.beginPath(); ctx.moveTo(from[0], from[1]); ctx.lineTo(to[0] - ux * head * 0.6, to[1] - uy * head * 0.6); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(to[0], to[1]);
    ctx.lineTo(to[0] - ux * head - uy * head * 0.45, to[1] - uy * head + ux * head * 0.45);
    ctx.lineTo(to[0] - ux * head + uy * head * 0.45, to[1] - uy * head - ux * head * 0.45);
    ctx.closePath(); ctx.fill();
  }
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

function onMove(ev) {
  if (!app.state) return;
  const cell = cellAt(ev.offsetX, ev.offsetY), map = app.map;
  const states = map.statesOf.get(cell);
  if (!states) {
    const lm = app.state.cellOfLandmark.get(cell);
    if (lm) $("hover").textContent = `landmark ${lm.number} (site ${lm.site}): click to remove`;
    else if (map.existingAt.has(cell)) $("hover").textContent = "existing landmark (kept)";
    else if (map.siteAt.has(cell)) $("hover").textContent = `candidate site ${map.siteAt.get(cell)}: click to add a landmark`;
    if (app.hoverState !== null) { app.hoverState = app.hoverConf = null; drawOverlay(); }
    return;
  }
  let state;
  if (app.heading === "mean") { // the most ambiguous heading of the cell
    state = states.reduce((a, b) => (app.state.un[b] < app.state.un[a] ? b : a));
  } else {
    state = states.find((k) => map.stateHeadings[k] === Number(app.heading));
  }
  if (state === undefined || state === app.hoverState) return;
  app.hoverState = state;
  showConfusions(state);
}

// -- actions ----------------------------------------------------------------------------
async function act(fn) {
  if (app.busy) return;
  app.busy = true;
  message("");
  try { await fn(); } catch (e) { message(e.message); app.clickStart = null; } finally { app.busy = false; }
}

function onClick(ev) {
  if (!app.state || app.auto) return;
  const cell = cellAt(ev.offsetX, ev.offsetY);
  const lm = app.state.cellOfLandmark.get(cell);
  const site = app.map.siteAt.get(cell);
  if (lm === undefined && site === undefined) return;
  app.clickStart = performance.now();
  act(async () => {
    applyState(lm !== undefined ? await api("DELETE", `/api/landmarks/${lm.site}`)
      : await api("POST", "/api/landmarks", { site }));
  });
}

function renderSuggestions() {
  const ol = $("suggestions");
  ol.innerHTML = "";
  for (const s of app.suggestions) {
    const li = document.createElement("li");
    li.textContent = `site ${s.site} (${s.x.toFixed(2)}, ${s.y.toFixed(2)}): ` +
      `gain ${s.gain >= 0 ? "+" : ""}${s.gain.toFixed(5)}`;
    li.dataset.site = String(s.site);
    li.onclick = () => act(async () => applyState(await api("POST", "/api/landmarks", { site: s.site })));
    ol.appendChild(li);
  }
}

async function suggest() {
  $("progress").textContent = "evaluating every candidate…";
  const doc = await api("POST", "/api/suggest");
  const cellOf = new Map(app.map.candidates.map((s, k) => [s, app.map.candidate_cells[k]]));
  app.suggestions = doc.candidates.map((c) => ({ ...c, cell: cellOf.get(c.site) }));
  $("progress").textContent = `suggestions in ${(1000 * doc.seconds).toFixed(0)} ms`;
  renderSuggestions();
  redraw();
}

function setAuto(running) {
  app.auto = running;
  for (const id of ["suggest", "auto", "export", "undo", "redo"]) $(id).disabled = running;
  $("stop").disabled = !running;
  if (!running && app.state) { $("undo").disabled = !app.state.can_undo; $("redo").disabled = !app.state.can_redo; }
}

async function pollAuto() {
  const job = await api("GET", "/api/auto");
  $("progress").textContent = job.running
    ? `Auto: ${job.picks} picks, objective ${fmt(job.objective)} (${job.seconds.toFixed(1)} s)`
    : `Auto ${job.stopped_by === "rule" ? "stopped by the rule" : job.stopped_by === "user" ? "stopped" : "failed"}` +
      ` after ${job.picks} picks (${job.seconds.toFixed(1)} s)` + (job.error ? `: ${job.error}` : "");
  if (job.running) {
    if (job.version !== app.state.version) applyState(await api("GET", "/api/state")); // live picks
    setTimeout(() => pollAuto().catch((e) => message(e.message)), 300);
    return;
  }
  setAuto(false);
  applyState(await api("GET", "/api/state"));
}

async function auto() {
  await api("POST", "/api/auto");
  setAuto(true);
  await pollAuto();
}

async function exportLayout() {
  const doc = await api("POST", "/api/export");
  $("exported").textContent = `Export: wrote ${doc.files.join(" and ")}`;
  $("exported").dataset.files = JSON.stringify(doc.files);
}

async function poll() { // other pages may change the layout: follow them
  if (app.busy || !app.state) return;
  try {
    const v = await api("GET", "/api/version");
    if (v.auto.running && !app.auto) { setAuto(true); pollAuto(); }
    if (!app.busy && !app.auto && v.version !== app.state.version) applyState(await api("GET", "/api/state"));
  } catch (e) { /* the server went away; keep the last picture */ }
}

async function main() {
  setupMap(await api("GET", "/api/map"));
  $("overlay").addEventListener("mousemove", onMove);
  $("overlay").addEventListener("mouseleave", () => { app.hoverState = app.hoverConf = null; drawOverlay(); });
  $("overlay").addEventListener("click", onClick);
  $("heading").addEventListener("change", (e) => { app.heading = e.target.value; app.hoverState = null; redraw(); });
  $("suggest").onclick = () => act(suggest);
  $("auto").onclick = () => act(auto);
  $("stop").onclick = () => api("POST", "/api/auto/stop").catch((e) => message(e.message));
  $("undo").onclick = () => act(async () => applyState(await api("POST", "/api/undo")));
  $("redo").onclick = () => act(async () => applyState(await api("POST", "/api/redo")));
  $("export").onclick = () => act(exportLayout);
  document.addEventListener("keydown", (e) => {
    if (!(e.ctrlKey || e.metaKey)) return;
    if (e.key === "z" && !$("undo").disabled) $("undo").click();
    if (e.key === "y" && !$("redo").disabled) $("redo").click();
  });
  applyState(await api("GET", "/api/state"));
  setInterval(poll, 1500);
}

main().catch((e) => message(`could not start: ${e.message}`));
