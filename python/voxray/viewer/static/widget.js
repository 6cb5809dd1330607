// The voxray notebook widget (anywidget): the viewer's render protocol over the widget's comm.
// The kernel renders; this page only shows frames, so it works on a remote machine with no GPU.
// Messages are those of `voxray view` (render, slice, pick), answered by voxray.viewer.frames.

const add = (a, b) => a.map((v, i) => v + b[i]);
const sub = (a, b) => a.map((v, i) => v - b[i]);
const scale = (a, s) => a.map((v) => v * s);
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => scale(a, 1 / Math.hypot(...a));
function rotate(v, k, deg) {
  const t = (deg * Math.PI) / 180, c = Math.cos(t), s = Math.sin(t);
  return add(add(scale(v, c), scale(cross(k, v), s)), scale(k, dot(k, v) * (1 - c)));
}

const MODES = ["mip", "minip", "xray", "average", "dvr", "iso"];
const AXES = { z: 0, y: 1, x: 2 };

function render({ model, el }) {
  const info = model.get("_info");
  el.classList.add("voxray-widget");
  el.innerHTML = `
    <div class="vx-bar">
      <select class="vx-mode">${MODES.map((m) => `<option>${m}</option>`).join("")}</select>
      <select class="vx-preset">${Object.keys(info.presets).map((p) => `<option>${p}</option>`).join("")}</select>
      <button class="vx-reset" title="reset the camera (or double-click the view)">reset</button>
      <span class="vx-status"></span>
    </div>
    <div class="vx-main">
      <img class="vx-frame" alt="3D view" draggable="false">
      <div class="vx-slices">
        ${["z", "y", "x"].map((a) => `<figure><img class="vx-slice" data-axis="${a}" alt="slice ${a}" draggable="false"><figcaption></figcaption></figure>`).join("")}
      </div>
    </div>`;
  const q = (s) => el.querySelector(s);
  const img = q(".vx-frame"), status = q(".vx-status"), modeSel = q(".vx-mode"), presetSel = q(".vx-preset");
  const slices = Object.fromEntries([...el.querySelectorAll(".vx-slice")].map((s) => [s.dataset.axis, s]));

  // The view state, read from the scene the kernel holds (`widget.scene` sets it too).
  let scene = null, cam = null, lastSent = "", nextId = 1, lastShown = 0, frames = 0;
  const cursor = info.shape.map((n) => Math.floor(n / 2));
  const urls = new Map();

  function readScene() {
    scene = JSON.parse(JSON.stringify(model.get("_scene")));
    const c = scene.camera;
    const forward = norm(sub(c.target, c.eye));
    cam = { forward, up: norm(c.up), target: c.target.slice(), distance: Math.hypot(...sub(c.target, c.eye)),
            zoom: c.zoom ?? 1, projection: c.projection ?? "orthographic", fov: c.fov ?? 30, view_width: c.view_width ?? null };
    modeSel.value = scene.mode;
    presetSel.disabled = !(scene.mode === "dvr");
    if (scene.transfer_function && scene.transfer_function.preset) presetSel.value = scene.transfer_function.preset;
  }

  function current() {
    const camera = { eye: sub(cam.target, scale(cam.forward, cam.distance)), target: cam.target, up: cam.up,
                     zoom: cam.zoom, projection: cam.projection, fov: cam.fov };
    if (cam.view_width !== null) camera.view_width = cam.view_width;
    return { ...scene, camera };
  }

  function publish() {
    // The kernel keeps the scene shown, so `widget.scene` reads what the user sees.
    const s = current();
    lastSent = JSON.stringify(s);
    model.set("_scene", s);
    model.save_changes();
  }

  function requestRender(interactive) {
    model.send({ type: "render", id: nextId++, interactive, scene: current() });
  }

  function requestSlices() {
    for (const axis of ["z", "y", "x"]) {
      model.send({ type: "slice", id: nextId++, axis, index: cursor[AXES[axis]],
                   window: scene.window, level: scene.level, colormap: scene.colormap });
    }
  }

  function show(target, key, buffer) {
    const url = URL.createObjectURL(new Blob([buffer], { type: "image/png" }));
    target.src = url;
    if (urls.has(key)) URL.revokeObjectURL(urls.get(key));
    urls.set(key, url);
  }

  model.on("msg:custom", (msg, buffers) => {
    if (msg.type === "frame") {
      if (msg.id < lastShown) return; // an older frame overtaken by a newer one
      lastShown = msg.id;
      frames += 1;
      show(img, "frame", buffers[0]);
      img.dataset.frames = String(frames);
      img.dataset.interactive = String(msg.interactive);
      status.textContent = `${msg.width}x${msg.height} ${msg.render_ms.toFixed(0)} ms`;
    } else if (msg.type === "slice") {
      show(slices[msg.axis], `slice:${msg.axis}`, buffers[0]);
      slices[msg.axis].nextElementSibling.textContent = `${msg.axis} ${msg.index + 1}/${msg.count}`;
    } else if (msg.type === "pick") {
      if (msg.voxel) {
        const v = msg.voxel; // (z, y, x)
        v.forEach((c, i) => { cursor[i] = Math.min(Math.max(Math.round(c), 0), info.shape[i] - 1); });
        requestSlices();
        status.textContent = `picked (${msg.world.map((c) => c.toFixed(1)).join(", ")})`;
      } else {
        status.textContent = "nothing picked there";
      }
    } else if (msg.type === "error") {
      status.textContent = msg.message;
    }
  });

  model.on("change:_scene", () => {
    if (JSON.stringify(model.get("_scene")) === lastSent) return; // our own change coming back
    readScene();
    requestRender(false);
    requestSlices();
  });

  // Drag turns the camera about its target; the wheel zooms; a click picks; double-click resets.
  let drag = null;
  img.addEventListener("pointerdown", (ev) => {
    img.setPointerCapture(ev.pointerId);
    drag = { x: ev.clientX, y: ev.clientY, x0: ev.clientX, y0: ev.clientY, moved: false };
  });
  img.addEventListener("pointermove", (ev) => {
    if (!drag) return;
    const dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
    drag.x = ev.clientX;
    drag.y = ev.clientY;
    if (Math.abs(ev.clientX - drag.x0) + Math.abs(ev.clientY - drag.y0) > 2) drag.moved = true;
    if (!drag.moved) return;
    const a = (dx * 180) / img.clientWidth, b = (dy * 180) / img.clientHeight;
    cam.forward = norm(rotate(cam.forward, cam.up, -a));
    const r = norm(cross(cam.forward, cam.up));
    cam.forward = norm(rotate(cam.forward, r, b));
    cam.up = norm(rotate(cam.up, r, b));
    requestRender(true);
  });
  img.addEventListener("pointerup", (ev) => {
    if (!drag) return;
    const moved = drag.moved;
    drag = null;
    if (moved) {
      publish();
      requestRender(false);
      return;
    }
    const r = img.getBoundingClientRect();
    const col = ((ev.clientX - r.left) / r.width) * scene.size[0];
    const row = ((ev.clientY - r.top) / r.height) * scene.size[1];
    model.send({ type: "pick", id: nextId++, scene: current(), row, col });
  });
  let wheelTimer = null;
  img.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    cam.zoom *= Math.pow(1.1, -ev.deltaY / 100);
    requestRender(true);
    clearTimeout(wheelTimer);
    wheelTimer = setTimeout(() => { publish(); requestRender(false); }, 150);
  }, { passive: false });
  const reset = () => {
    cam.forward = info.medical ? [0, -1, 0] : [0, 0, 1];
    cam.up = info.medical ? [0, 0, 1] : [0, -1, 0];
    cam.target = info.center.slice();
    cam.zoom = 1;
    publish();
    requestRender(false);
  };
  img.addEventListener("dblclick", reset);
  q(".vx-reset").addEventListener("click", reset);
  modeSel.addEventListener("change", () => {
    scene.mode = modeSel.value;
    presetSel.disabled = scene.mode !== "dvr";
    publish();
    requestRender(false);
  });
  presetSel.addEventListener("change", () => {
    scene.transfer_function = { preset: presetSel.value };
    publish();
    requestRender(false);
  });
  // The wheel over a slice pages through the slices.
  for (const [axis, s] of Object.entries(slices)) {
    s.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      const i = AXES[axis];
      cursor[i] = Math.min(Math.max(cursor[i] + (ev.deltaY > 0 ? 1 : -1), 0), info.shape[i] - 1);
      model.send({ type: "slice", id: nextId++, axis, index: cursor[i], window: scene.window,
                   level: scene.level, colormap: scene.colormap });
    }, { passive: false });
  }

  readScene();
  requestRender(false);
  requestSlices();
  return () => { for (const u of urls.values()) URL.revokeObjectURL(u); };
}

export default { render };
