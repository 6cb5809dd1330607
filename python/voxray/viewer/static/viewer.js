// The voxray viewer page: sends the view state over a WebSocket, shows the frames the server
// renders with voxray's core. No build step, nothing fetched from elsewhere.
"use strict";

const token = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);

// -- small vector helpers -------------------------------------------------------------------
const add = (a, b) => a.map((v, i) => v + b[i]);
const scale = (a, s) => a.map((v) => v * s);
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => scale(a, 1 / Math.hypot(...a));
// Rodrigues: v turned by `deg` degrees about unit axis k.
function rotate(v, k, deg) {
  const t = (deg * Math.PI) / 180, c = Math.cos(t), s = Math.sin(t);
  return add(add(scale(v, c), scale(cross(k, v), s)), scale(k, dot(k, v) * (1 - c)));
}

// -- state ----------------------------------------------------------------------------------
const state = {
  info: null, mode: "mip", colormap: "gray", window: null, level: null, preset: "auto", tf: [],
  shade: false, isoLevel: 0, stepFactor: 1, interpolation: "trilinear", projection: "orthographic",
  crop: [0, 1, 0, 1, 0, 1], size: [512, 512], cursor: [0, 0, 0],
  camera: { forward: [0, 0, 1], up: [0, -1, 0], target: [0, 0, 0], zoom: 1 },
  layers: [], blend: "over",
};
const stats = { frames: 0, interactiveFrames: 0, lastId: 0, lastFullId: 0, lastMeta: null, times: [], errors: [], picks: 0, slices: 0, latencies: [] };
let nextId = 1;
let lastFullBlob = null;
let frameUrl = null;

const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws?token=${encodeURIComponent(token)}`);
ws.binaryType = "blob";
let expecting = null; // the metadata of the binary message that comes next

function send(msg) {
  if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg));
}

function resetCamera() {
  // Medical volumes open in the anterior view (superior up, the patient's right on the
  // screen's left, as the coronal panel); others in the array's own x right, y down.
  const medical = state.info.medical;
  state.camera = { forward: medical ? [0, -1, 0] : [0, 0, 1], up: medical ? [0, 0, 1] : [0, -1, 0],
                   target: state.info.center.slice(), zoom: 1 };
}

function cropWorld() {
  const b = state.info.bounds, c = state.crop;
  if (c.every((v, i) => v === (i % 2 ? 1 : 0))) return null;
  const at = (axis, f) => b[axis] + f * (b[axis + 3] - b[axis]);
  return [at(0, c[0]), at(0, c[1]), at(1, c[2]), at(1, c[3]), at(2, c[4]), at(2, c[5])];
}

function scene() {
  const c = state.camera;
  const eye = add(c.target, scale(c.forward, -4 * state.info.radius));
  const both = state.window !== null && state.level !== null;
  return {
    mode: state.mode, size: state.size,
    camera: { eye, target: c.target, up: c.up, zoom: c.zoom, projection: state.projection, fov: 30 },
    step: state.stepFactor === 1 ? null : 0.5 * Math.min(...state.info.spacing) * state.stepFactor,
    interpolation: state.interpolation,
    window: both ? state.window : null, level: both ? state.level : null, colormap: state.colormap,
    transfer_function: { points: state.tf }, shade: state.shade, iso_level: state.isoLevel,
    crop: cropWorld(),
    // Layers are drawn with the volume in DVR (and over the slices in every mode).
    layers: state.mode === "dvr" ? sceneLayers() : [], blend: state.blend,
  };
}

// The layers as scene entries (see voxray.scene): what the server draws with the volume.
function sceneLayers() {
  return state.layers.filter((l) => l.visible).map((l) => {
    const e = { volume: l.key, opacity: l.opacity };
    if (l.kind === "labels") {
      e.labels = l.table || "default";
      e.hidden_labels = [...l.hidden];
    } else {
      e.colormap = l.colormap;
      if (l.threshold !== null) e.threshold = l.threshold;
    }
    return e;
  });
}

// The 3D view fills its part of the window and follows its size.
let resizeTimer = null;
new ResizeObserver(() => {
  const el = $("view3d");
  const w = Math.max(64, Math.min(2048, Math.round(el.clientWidth))), h = Math.max(64, Math.min(2048, Math.round(el.clientHeight)));
  if (w === state.size[0] && h === state.size[1]) return;
  state.size = [w, h];
  clearTimeout(resizeTimer);
  resizeTimer = setTimeout(() => { requestRender(false); for (const a of ["z", "y", "x"]) drawSlice(a); }, 120);
}).observe($("view3d"));

function requestRender(interactive) {
  if (!state.info) return;
  stats.lastId = nextId++;
  send({ type: "render", id: stats.lastId, interactive, scene: scene(), sent: performance.now(),
         figure: $("figure").checked });
  sentAt.set(stats.lastId, performance.now());
}
const sentAt = new Map();

function requestSlices(axes = ["z", "y", "x"]) {
  if (!state.info) return;
  const both = state.window !== null && state.level !== null;
  for (const axis of axes) {
    const index = state.cursor[{ z: 0, y: 1, x: 2 }[axis]];
    send({
      type: "slice", id: nextId++, axis, index, colormap: state.colormap,
      window: both ? state.window : null, level: both ? state.level : null, contours: [state.isoLevel],
      layers: sceneLayers(),
    });
  }
}

// -- messages -------------------------------------------------------------------------------
ws.onmessage = (ev) => {
  if (typeof ev.data !== "string") {
    const meta = expecting;
    expecting = null;
    if (!meta) return;
    if (meta.type === "frame") showFrame(meta, ev.data);
    else if (meta.type === "slice") showSlice(meta, ev.data);
    return;
  }
  const msg = JSON.parse(ev.data);
  if (msg.type === "frame" || msg.type === "slice") expecting = msg;
  else if (msg.type === "info") init(msg);
  else if (msg.type === "layer") addLayer(msg);
  else if (msg.type === "pick") onPick(msg);
  else if (msg.type === "scene") download(new Blob([JSON.stringify(msg.scene, null, 1)], { type: "application/json" }), "scene.json");
  else if (msg.type === "roi") {
    stats.lastRoi = msg;
    const unit = state.info.medical ? " mm3" : "";
    $("roi-result").textContent = msg.voxels ? `${msg.voxels} voxels, ${msg.volume.toPrecision(4)}${unit}; mean ` +
      `${msg.mean.toPrecision(4)} +- ${msg.std.toPrecision(3)}, min ${msg.min.toPrecision(4)}, max ${msg.max.toPrecision(4)}`
      : "no voxel inside";
  } else if (msg.type === "error") {
    stats.errors.push(msg.message);
    $("error").textContent = msg.message;
  }
};

function init(info) {
  // A new volume starts afresh in what depends on its data (crop, window/level, the transfer
  // function, the iso level, slices, camera, layers); the mode and projection carry over.
  // Another frame of the same series keeps the whole view.
  const first = state.info === null;
  const sameSeries = info.keep_view && state.info && state.info.name === info.name;
  state.info = info;
  showTime(info);
  if (sameSeries) {
    requestRender(false);
    requestSlices();
    return;
  }
  if (!first) {
    state.layers = [];
    showLayers();
    state.crop = [0, 1, 0, 1, 0, 1];
    state.window = state.level = null;
    $("window").value = "";
    $("level").value = "";
    state.preset = "auto";
    measured.length = 0;
    $("measure").textContent = "";
    $("roi-result").textContent = "";
  }
  $("volume-name").textContent = `${info.name}: ${info.shape.join(" x ")} ${info.dtype}, values ${info.range.map((v) => +v.toPrecision(4)).join(" .. ")}`;
  const sel = $("preset");
  sel.innerHTML = "";
  for (const name of Object.keys(info.presets)) sel.add(new Option(name, name));
  sel.value = state.preset in info.presets ? state.preset : "auto";
  state.tf = info.presets[sel.value].map((p) => p.slice());
  const iso = $("iso-level");
  iso.min = info.range[0];
  iso.max = info.range[1];
  iso.step = (info.range[1] - info.range[0]) / 500 || 1;
  state.isoLevel = (info.range[0] + info.range[1]) / 2;
  iso.value = state.isoLevel;
  $("iso-value").textContent = (+state.isoLevel).toPrecision(4);
  state.cursor = info.shape.map((n) => Math.floor(n / 2));
  buildCrop();
  resetCamera();
  drawEditor();
  updatePanels();
  $("error").textContent = "";
  requestRender(false);
  requestSlices();
}

function showFrame(meta, blob) {
  const t0 = sentAt.get(meta.id);
  sentAt.delete(meta.id);
  for (const id of sentAt.keys()) if (id < meta.id) sentAt.delete(id);
  const now = performance.now();
  stats.frames++;
  stats.lastMeta = meta;
  stats.times.push(now);
  while (stats.times.length && stats.times[0] < now - 1000) stats.times.shift();
  if (meta.interactive) stats.interactiveFrames++;
  else {
    stats.lastFullId = meta.id;
    lastFullBlob = blob;
  }
  const old = frameUrl;
  frameUrl = URL.createObjectURL(blob);
  const img = $("frame");
  img.onload = () => { if (old) URL.revokeObjectURL(old); };
  img.src = frameUrl;
  img.dataset.id = meta.id;
  img.dataset.interactive = meta.interactive;
  img.dataset.width = meta.width;
  const latency = t0 === undefined ? NaN : now - t0;
  if (!isNaN(latency)) stats.latencies.push([meta.interactive, latency, meta.render_ms]);
  if (stats.latencies.length > 1000) stats.latencies.shift();
  $("status").textContent = `frame ${meta.width}x${meta.height}${meta.interactive ? " (moving)" : ""}: ` +
    `${meta.render_ms.toFixed(0)} ms render, ${isNaN(latency) ? "?" : latency.toFixed(0)} ms to screen, ` +
    `${stats.times.length} fps`;
  showLabels($("labels3d"), meta.labels);
}

function showLabels(el, labels) {
  el.innerHTML = "";
  if (!labels) return;
  for (const side of ["left", "right", "top", "bottom"]) {
    const s = document.createElement("span");
    s.className = side;
    s.textContent = labels[side];
    el.appendChild(s);
  }
}

// -- slices ---------------------------------------------------------------------------------
const slices = {};

async function showSlice(meta, blob) {
  const bitmap = await createImageBitmap(blob);
  slices[meta.axis] = { meta, bitmap };
  stats.slices++;
  drawSlice(meta.axis);
}

function drawSlice(axis) {
  const s = slices[axis];
  if (!s) return;
  const box = document.querySelector(`.slice[data-axis=${axis}]`);
  const canvas = box.querySelector("canvas");
  const { meta, bitmap } = s;
  canvas.width = meta.width;
  canvas.height = Math.round(meta.height * meta.aspect);
  canvas.dataset.index = meta.index;
  // Shown as large as the panel allows, keeping the physical aspect.
  const k = Math.min((box.clientWidth * 0.92) / canvas.width, (box.clientHeight * 0.88) / canvas.height);
  canvas.style.width = `${canvas.width * k}px`;
  canvas.style.height = `${canvas.height * k}px`;
  const g = canvas.getContext("2d");
  g.imageSmoothingEnabled = false;
  g.drawImage(bitmap, 0, 0, canvas.width, canvas.height);
  g.save();
  g.scale(1, meta.aspect);
  g.strokeStyle = "#ff0";
  g.lineWidth = 1;
  for (const line of meta.contours) {
    g.beginPath();
    line.points.forEach(([x, y], i) => (i ? g.lineTo(x + 0.5, y + 0.5) : g.moveTo(x + 0.5, y + 0.5)));
    if (line.closed) g.closePath();
    g.stroke();
  }
  // The crosshair: the cursor voxel in this slice's pixels.
  const m = meta.voxel_to_pixel.matrix, off = meta.voxel_to_pixel.offset;
  const d = state.cursor.map((v, i) => v - off[i]);
  const px = [dot(m[0], d), dot(m[1], d)];
  g.strokeStyle = "#0cf";
  g.beginPath();
  g.moveTo(px[0] + 0.5, 0); g.lineTo(px[0] + 0.5, meta.height);
  g.moveTo(0, px[1] + 0.5); g.lineTo(meta.width, px[1] + 0.5);
  g.stroke();
  g.restore();
  canvas.dataset.cross = `${px[0].toFixed(2)},${px[1].toFixed(2)}`;
  box.querySelector(".caption").textContent = `${meta.plane || `${axis} slice`} ${meta.index + 1}/${meta.count}`;
  showLabels(box.querySelector(".labels"), meta.labels);
}

for (const box of document.querySelectorAll(".slice")) {
  const canvas = box.querySelector("canvas");
  canvas.addEventListener("click", (ev) => {
    const s = slices[box.dataset.axis];
    if (!s) return;
    const r = canvas.getBoundingClientRect();
    const col = ((ev.clientX - r.left) / r.width) * s.meta.width - 0.5;
    const row = ((ev.clientY - r.top) / r.height) * s.meta.height - 0.5;
    const p = s.meta.pixel_to_voxel;
    const vox = p.map((c) => c[0] * col + c[1] * row + c[2]);
    const own = { z: 0, y: 1, x: 2 }[box.dataset.axis];
    state.cursor = vox.map((v, i) => (i === own ? state.cursor[i] : clampIndex(Math.round(v), i)));
    drawSlice(box.dataset.axis);
    requestSlices(["z", "y", "x"].filter((a) => a !== box.dataset.axis));
  });
}

// The wheel over a slice pages through its slices; a right-drag anywhere sets window/level.
for (const box of document.querySelectorAll(".slice")) {
  const canvas = box.querySelector("canvas");
  box.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    const s = slices[box.dataset.axis];
    if (!s) return;
    const i = { z: 0, y: 1, x: 2 }[box.dataset.axis];
    state.cursor[i] = clampIndex(state.cursor[i] + (ev.deltaY > 0 ? 1 : -1), i);
    requestSlices([box.dataset.axis]);
  }, { passive: false });
  canvas.addEventListener("contextmenu", (ev) => ev.preventDefault());
  canvas.addEventListener("pointerdown", (ev) => { if (ev.button === 2) startLevelling(ev, canvas); });
}

// Window/level by right-drag: right widens the window, down lowers the level (as in most
// medical viewers), in steps of the volume's robust range per panel width.
let levelling = null;
function startLevelling(ev, el) {
  const rr = state.info.robust_range;
  const span = rr[1] - rr[0] || 1;
  levelling = { x: ev.clientX, y: ev.clientY, w: state.window ?? span, l: state.level ?? (rr[0] + rr[1]) / 2,
                span, width: el.clientWidth || 300 };
  el.setPointerCapture(ev.pointerId);
  el.addEventListener("pointermove", moveLevelling);
  el.addEventListener("pointerup", function done() {
    el.removeEventListener("pointermove", moveLevelling);
    el.removeEventListener("pointerup", done);
    levelling = null;
    requestRender(false);
    requestSlices();
  });
}
function moveLevelling(ev) {
  if (!levelling) return;
  const k = levelling.span / levelling.width;
  state.window = Math.max(levelling.w + (ev.clientX - levelling.x) * k, levelling.span * 1e-3);
  state.level = levelling.l - (ev.clientY - levelling.y) * k;
  $("window").value = +state.window.toPrecision(5);
  $("level").value = +state.level.toPrecision(5);
  requestRender(true);
  requestSlices();
}

function clampIndex(v, axis) {
  return Math.min(Math.max(v, 0), state.info.shape[axis] - 1);
}

// The last picked points, for distances and angles (world units).
const measured = [];
function showMeasure() {
  const unit = state.info.medical ? " mm" : "";
  const n = measured.length;
  let text = n ? `point (${measured[n - 1].map((v) => v.toFixed(1)).join(", ")})` : "";
  if (n >= 2) text += `; distance ${Math.hypot(...measured[n - 1].map((v, i) => v - measured[n - 2][i])).toFixed(2)}${unit}`;
  if (n >= 3) {
    const u = measured[n - 3].map((v, i) => v - measured[n - 2][i]), w = measured[n - 1].map((v, i) => v - measured[n - 2][i]);
    const c = dot(u, w) / (Math.hypot(...u) * Math.hypot(...w));
    text += `; angle ${((Math.acos(Math.min(Math.max(c, -1), 1)) * 180) / Math.PI).toFixed(1)} degrees`;
  }
  $("measure").textContent = text;
}

function cursorWorld() {
  const a = state.info.affine, [z, y, x] = state.cursor;
  return [0, 1, 2].map((r) => a[r][0] * x + a[r][1] * y + a[r][2] * z + a[r][3]);
}

function onPick(msg) {
  stats.picks++;
  stats.lastPick = msg;
  $("pick-labels").textContent = (msg.labels || []).filter((l) => l.value).map((l) => `label ${l.value} ${l.name}`).join("; ");
  if (!msg.voxel) return;
  measured.push(msg.world);
  if (measured.length > 3) measured.shift();
  showMeasure();
  state.cursor = msg.voxel.map((v, i) => clampIndex(Math.round(v), i));
  requestSlices();
}

// -- the 3D view: drag, wheel, keys ---------------------------------------------------------
const view = $("view3d");
const img = $("frame");
let drag = null;

img.addEventListener("contextmenu", (ev) => ev.preventDefault());
img.addEventListener("pointerdown", (ev) => {
  if (ev.button === 2 && !ev.shiftKey) { startLevelling(ev, img); return; }
  img.setPointerCapture(ev.pointerId);
  drag = { x: ev.clientX, y: ev.clientY, x0: ev.clientX, y0: ev.clientY, pan: ev.shiftKey || ev.button === 1, moved: false };
  view.focus();
});
img.addEventListener("pointermove", (ev) => {
  if (!drag) return;
  const dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
  drag.x = ev.clientX;
  drag.y = ev.clientY;
  if (Math.abs(ev.clientX - drag.x0) + Math.abs(ev.clientY - drag.y0) > 2) drag.moved = true;
  if (!drag.moved) return;
  const c = state.camera;
  const right = cross(c.forward, c.up);
  if (drag.pan) {
    const px = (stats.lastMeta ? stats.lastMeta.pixel : 1) * (state.size[0] / img.clientWidth);
    c.target = add(c.target, add(scale(right, -dx * px), scale(c.up, dy * px)));
  } else {
    // Turn the camera about the target: horizontal drags about the up axis, vertical about right.
    const a = (dx * 180) / img.clientWidth, b = (dy * 180) / img.clientHeight;
    c.forward = norm(rotate(c.forward, c.up, -a));
    const r2 = cross(c.forward, c.up);
    c.forward = norm(rotate(c.forward, norm(r2), b));
    c.up = norm(rotate(c.up, norm(r2), b));
  }
  requestRender(true);
});
img.addEventListener("pointerup", (ev) => {
  if (!drag) return;
  const moved = drag.moved;
  drag = null;
  if (moved) {
    requestRender(false);
    return;
  }
  // A click: pick the point under the cursor.
  const r = img.getBoundingClientRect();
  const col = ((ev.clientX - r.left) / r.width) * state.size[0];
  const row = ((ev.clientY - r.top) / r.height) * state.size[1];
  send({ type: "pick", id: nextId++, scene: scene(), row, col });
});
img.addEventListener("dblclick", () => { resetCamera(); requestRender(false); });
let wheelTimer = null;
img.addEventListener("wheel", (ev) => {
  ev.preventDefault();
  state.camera.zoom *= Math.pow(1.1, -ev.deltaY / 100);
  requestRender(true);
  clearTimeout(wheelTimer);
  wheelTimer = setTimeout(() => requestRender(false), 150);
}, { passive: false });
const SHORTCUTS = [
  ["drag", "turn the view"], ["shift-drag, middle-drag", "pan"], ["right-drag", "window (left/right) and level (up/down)"],
  ["wheel", "zoom the 3D view; page through a slice"], ["click", "pick a point (slices follow)"],
  ["double-click", "reset the camera"], ["arrow keys", "turn by 5 degrees"], ["+ / -", "zoom"], ["?", "this list"],
];
function toggleHelp() {
  let box = $("help");
  if (!box) {
    box = document.createElement("div");
    box.id = "help";
    box.innerHTML = "<h2>Shortcuts</h2><table>" +
      SHORTCUTS.map(([k, v]) => `<tr><th>${k}</th><td>${v}</td></tr>`).join("") + "</table>";
    box.addEventListener("click", () => box.remove());
    document.body.appendChild(box);
  } else {
    box.remove();
  }
}
document.addEventListener("keydown", (ev) => {
  if (ev.key === "?" && !(ev.target instanceof HTMLInputElement)) { ev.preventDefault(); toggleHelp(); }
  else if (ev.key === "Escape" && $("help")) $("help").remove();
});

view.addEventListener("keydown", (ev) => {
  const c = state.camera;
  const right = norm(cross(c.forward, c.up));
  const turn = { ArrowLeft: [c.up, 5], ArrowRight: [c.up, -5], ArrowUp: [right, 5], ArrowDown: [right, -5] }[ev.key];
  if (turn) {
    c.forward = norm(rotate(c.forward, turn[0], turn[1]));
    c.up = norm(rotate(c.up, turn[0], turn[1]));
  } else if (ev.key === "+" || ev.key === "=") c.zoom *= 1.25;
  else if (ev.key === "-") c.zoom /= 1.25;
  else return;
  ev.preventDefault();
  requestRender(false);
});

// -- transfer function editor ---------------------------------------------------------------
const editor = $("tf-editor");
let editing = null;

function editorX(value) {
  const [lo, hi] = state.info.range;
  return ((value - lo) / (hi - lo || 1)) * editor.width;
}
function editorValue(x) {
  const [lo, hi] = state.info.range;
  return lo + (x / editor.width) * (hi - lo);
}

function drawEditor() {
  const g = editor.getContext("2d");
  g.fillStyle = "#000";
  g.fillRect(0, 0, editor.width, editor.height);
  const counts = state.info.histogram.counts;
  const top = Math.log1p(Math.max(...counts));
  g.fillStyle = "#444";
  const bw = editor.width / counts.length;
  counts.forEach((n, i) => {
    const h = (Math.log1p(n) / top) * editor.height;
    g.fillRect(i * bw, editor.height - h, Math.ceil(bw), h);
  });
  g.strokeStyle = "#fff";
  g.beginPath();
  state.tf.forEach((p, i) => {
    const x = editorX(p[0]), y = editor.height * (1 - p[4]);
    i ? g.lineTo(x, y) : g.moveTo(x, y);
  });
  g.stroke();
  for (const p of state.tf) {
    g.fillStyle = `rgb(${p[1] * 255},${p[2] * 255},${p[3] * 255})`;
    g.fillRect(editorX(p[0]) - 3, editor.height * (1 - p[4]) - 3, 7, 7);
  }
}

function nearestPoint(ev) {
  const r = editor.getBoundingClientRect();
  const x = ((ev.clientX - r.left) / r.width) * editor.width, y = ((ev.clientY - r.top) / r.height) * editor.height;
  let best = -1, dist = 8;
  state.tf.forEach((p, i) => {
    const d = Math.hypot(editorX(p[0]) - x, editor.height * (1 - p[4]) - y);
    if (d < dist) { dist = d; best = i; }
  });
  return { best, x, y };
}

let selected = null; // the point the colour input edits
editor.addEventListener("pointerdown", (ev) => {
  if (ev.button !== 0) return;
  const { best } = nearestPoint(ev);
  if (best >= 0) {
    editing = selected = best;
    editor.setPointerCapture(ev.pointerId);
    const p = state.tf[best];
    const hex = (v) => Math.round(v * 255).toString(16).padStart(2, "0");
    $("tf-colour").value = `#${hex(p[1])}${hex(p[2])}${hex(p[3])}`;
  }
});
$("tf-colour").addEventListener("input", (ev) => {
  if (selected === null || !state.tf[selected]) return;
  const v = ev.target.value;
  const p = state.tf[selected];
  [1, 3, 5].forEach((k, i) => { p[1 + i] = parseInt(v.slice(k, k + 2), 16) / 255; });
  drawEditor();
  requestRender(false);
});
editor.addEventListener("pointermove", (ev) => {
  if (editing === null) return;
  const { x, y } = nearestPoint(ev);
  const p = state.tf[editing];
  const lo = editing > 0 ? state.tf[editing - 1][0] : -Infinity, hi = editing < state.tf.length - 1 ? state.tf[editing + 1][0] : Infinity;
  p[0] = Math.min(Math.max(editorValue(x), lo), hi);
  p[4] = Math.min(Math.max(1 - y / editor.height, 0), 1);
  drawEditor();
  requestRender(true);
});
editor.addEventListener("pointerup", () => { if (editing !== null) { editing = null; requestRender(false); } });
editor.addEventListener("dblclick", (ev) => {
  const { x, y } = nearestPoint(ev);
  const v = editorValue(x);
  let i = state.tf.findIndex((p) => p[0] > v);
  if (i < 0) i = state.tf.length;
  const ref = state.tf[Math.max(0, Math.min(i, state.tf.length - 1))];
  state.tf.splice(i, 0, [v, ref[1], ref[2], ref[3], Math.min(Math.max(1 - y / editor.height, 0), 1)]);
  drawEditor();
  requestRender(false);
});
editor.addEventListener("contextmenu", (ev) => {
  ev.preventDefault();
  const { best } = nearestPoint(ev);
  if (best >= 0 && state.tf.length > 1) { state.tf.splice(best, 1); drawEditor(); requestRender(false); }
});

// -- controls -------------------------------------------------------------------------------
function updatePanels() {
  const colour = state.mode === "dvr" || state.mode === "iso";
  $("projection-controls").style.display = colour ? "none" : "";
  $("dvr-controls").style.display = state.mode === "dvr" ? "" : "none";
  $("iso-controls").style.display = state.mode === "iso" ? "" : "none";
}

function numberOrNull(el) {
  const v = parseFloat(el.value);
  return Number.isFinite(v) ? v : null;
}

$("mode").addEventListener("change", (e) => { state.mode = e.target.value; updatePanels(); requestRender(false); });
$("colormap").addEventListener("change", (e) => { state.colormap = e.target.value; requestRender(false); requestSlices(); });
for (const id of ["window", "level"]) {
  $(id).addEventListener("change", () => {
    state.window = numberOrNull($("window"));
    state.level = numberOrNull($("level"));
    requestRender(false);
    requestSlices();
  });
}
$("preset").addEventListener("change", (e) => {
  state.preset = e.target.value;
  state.tf = state.info.presets[state.preset].map((p) => p.slice());
  drawEditor();
  requestRender(false);
});
$("shade").addEventListener("change", (e) => { state.shade = e.target.checked; requestRender(false); });
$("iso-level").addEventListener("input", (e) => {
  state.isoLevel = parseFloat(e.target.value);
  $("iso-value").textContent = state.isoLevel.toPrecision(4);
  requestRender(true);
});
$("iso-level").addEventListener("change", () => { requestRender(false); requestSlices(); });
$("step").addEventListener("input", (e) => {
  state.stepFactor = parseFloat(e.target.value);
  $("step-value").textContent = `${state.stepFactor}x`;
  requestRender(true);
});
$("step").addEventListener("change", () => requestRender(false));
$("interpolation").addEventListener("change", (e) => { state.interpolation = e.target.value; requestRender(false); });
$("projection").addEventListener("change", (e) => { state.projection = e.target.value; requestRender(false); });

function buildCrop() {
  const box = $("crop");
  box.innerHTML = "";
  ["x min", "x max", "y min", "y max", "z min", "z max"].forEach((name, i) => {
    const label = document.createElement("label");
    label.textContent = name;
    const input = document.createElement("input");
    Object.assign(input, { type: "range", min: 0, max: 1, step: 0.01, value: state.crop[i] });
    input.addEventListener("input", () => { state.crop[i] = parseFloat(input.value); requestRender(true); });
    input.addEventListener("change", () => requestRender(false));
    label.appendChild(input);
    box.appendChild(label);
  });
}

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.appendChild(a);
  a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}

$("save-png").addEventListener("click", () => { if (lastFullBlob) download(lastFullBlob, "voxray.png"); });
$("save-scene").addEventListener("click", () => send({ type: "scene", scene: scene() }));
$("ply").addEventListener("click", () => {
  const a = document.createElement("a");
  a.href = `api/mesh.ply?token=${encodeURIComponent(token)}&level=${state.isoLevel}`;
  a.download = "isosurface.ply";
  document.body.appendChild(a);
  a.click();
  a.remove();
});
$("roi").addEventListener("click", () => send({ type: "roi", id: nextId++, centre: cursorWorld(),
                                                 radius: parseFloat($("roi-radius").value) }));
$("figure").addEventListener("change", () => requestRender(false));
$("open").addEventListener("click", () => send({ type: "open", path: $("open-path").value }));

// -- layers: overlays and label maps drawn with the volume ------------------------------------
function addLayer(msg) {
  const l = { key: msg.key, kind: msg.kind, opacity: msg.kind === "labels" ? 1 : 0.8, visible: true,
              colormap: "hot", threshold: null, table: msg.table || null, labels: msg.labels || [], hidden: new Set(),
              range: msg.range };
  state.layers.push(l);
  showLayers();
  requestRender(false);
  requestSlices();
}

function showLayers() {
  const list = $("layer-list");
  list.innerHTML = "";
  state.layers.forEach((l, i) => {
    const box = document.createElement("div");
    box.className = "layer";
    box.dataset.layer = String(i);
    const title = document.createElement("div");
    title.className = "title";
    title.textContent = `${l.kind}: ${l.key}`;
    box.appendChild(title);
    const row = document.createElement("div");
    row.className = "row";
    const vis = document.createElement("input");
    vis.type = "checkbox";
    vis.checked = l.visible;
    vis.title = "show";
    vis.className = "layer-visible";
    vis.addEventListener("change", () => { l.visible = vis.checked; redraw(); });
    const op = document.createElement("input");
    op.type = "range"; op.min = "0"; op.max = "1"; op.step = "0.05"; op.value = String(l.opacity);
    op.title = "opacity";
    op.className = "layer-opacity";
    op.addEventListener("change", () => { l.opacity = parseFloat(op.value); redraw(); });
    const del = document.createElement("button");
    del.textContent = "Remove";
    del.addEventListener("click", () => { state.layers.splice(i, 1); showLayers(); redraw(); });
    row.append(vis, op, del);
    box.appendChild(row);
    if (l.kind === "overlay") {
      const cm = document.createElement("select");
      cm.className = "layer-colormap";
      for (const name of ["hot", "inferno", "magma", "viridis", "gray", "green", "magenta", "cyan", "yellow", "red", "blue"]) cm.add(new Option(name, name));
      cm.value = l.colormap;
      cm.addEventListener("change", () => { l.colormap = cm.value; redraw(); });
      const th = document.createElement("input");
      th.type = "number"; th.step = "any"; th.placeholder = "threshold";
      th.className = "layer-threshold";
      th.value = l.threshold === null ? "" : String(l.threshold);
      th.addEventListener("change", () => { l.threshold = th.value === "" ? null : parseFloat(th.value); redraw(); });
      const r2 = document.createElement("div");
      r2.className = "row";
      r2.append(cm, th);
      box.appendChild(r2);
    } else {
      const labels = document.createElement("div");
      labels.className = "label-list";
      for (const lab of l.labels) {
        const item = document.createElement("label");
        const on = document.createElement("input");
        on.type = "checkbox";
        on.checked = !l.hidden.has(lab.value);
        on.dataset.value = String(lab.value);
        on.addEventListener("change", () => { if (on.checked) l.hidden.delete(lab.value); else l.hidden.add(lab.value); redraw(); });
        const sw = document.createElement("span");
        sw.className = "swatch";
        sw.style.background = `rgb(${lab.color.map((c) => Math.round(255 * c)).join(",")})`;
        const name = document.createElement("span");
        name.textContent = `${lab.value} ${lab.name}`;
        item.append(on, sw, name);
        labels.appendChild(item);
      }
      box.appendChild(labels);
    }
    list.appendChild(box);
  });
}

function redraw() {
  requestRender(false);
  requestSlices();
}

function showTime(info) {
  const n = info.frames || 1;
  $("time-row").hidden = n <= 1;
  const t = $("time");
  t.max = String(Math.max(0, n - 1));
  t.value = String(info.frame || 0);
  $("time-value").textContent = n > 1 ? `${(info.frame || 0) + 1} / ${n}` : "";
}

$("layer-add").addEventListener("click", () => send({ type: "layer", id: nextId++, path: $("layer-path").value,
                                                       kind: $("layer-kind").value, table: $("layer-table").value }));
$("blend").addEventListener("change", () => { state.blend = $("blend").value; redraw(); });
$("time").addEventListener("change", () => send({ type: "open", path: state.info.name, frame: parseInt($("time").value, 10) }));

// For tests and the curious: the page's state and counters.
window.voxrayViewer = { state, stats, requestRender, requestSlices, scene, send, sceneLayers };
