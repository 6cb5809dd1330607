"""What the viewer's server computes for a client, without any networking: frames of the 3D
view, slices with contours, picks, volume info. Each function is a plain call that releases the
GIL inside the core, so the server runs them on worker threads."""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass

import numpy as np

from voxray._errors import ParameterError
from voxray.scene import Scene

#: Frames while the mouse moves: this fraction of the size per side, and the step times this.
INTERACTIVE_SCALE = 0.5
INTERACTIVE_STEP = 2.0
#: Interactive frames of a multiscale volume use the finest level at most this big per side.
COARSE_SIDE = 256
#: Largest frame side a client may ask for.
MAX_SIDE = 4096
#: Most samples one frame may take (a client cannot hold the server for more than seconds).
MAX_SAMPLES = 2e10

_LABELS = {0: ("R", "L"), 1: ("A", "P"), 2: ("S", "I")}  # world RAS+: +x R, +y A, +z S
_MEDICAL = ("nifti", "dicom", "nrrd", "metaimage")


@dataclass
class Loaded:
    """A volume the server holds, with what the page needs to know about it."""

    key: str
    volume: object
    medical: bool
    info: dict
    #: A coarser multiscale level for interactive frames (OME-Zarr), and its index.
    coarse: object = None
    coarse_level: int = 0


def png_bytes(pixels: np.ndarray) -> bytes:
    """Encode 8-bit grey, RGB or RGBA as PNG, quickly (low compression)."""
    from PIL import Image as PILImage

    buf = io.BytesIO()
    PILImage.fromarray(pixels).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def label(direction) -> str:
    """The anatomical label (RAS+) of the world axis nearest ``direction``.

    Examples
    --------
    >>> from voxray.viewer.frames import label
    >>> label((0.1, -0.9, 0.2)), label((1, 0, 0))
    ('P', 'R')
    """
    d = np.asarray(direction, float)
    a = int(np.argmax(np.abs(d)))
    return _LABELS[a][0 if d[a] > 0 else 1]


def edge_labels(right, up) -> dict:
    """Labels for the four edges of a picture whose +column is ``right`` and -row is ``up``."""
    r, u = np.asarray(right, float), np.asarray(up, float)
    return {"right": label(r), "left": label(-r), "top": label(u), "bottom": label(-u)}


def describe(key: str, vol, kind: str | None = None) -> Loaded:
    """A volume held for a client, with what its page needs to know (``kind``: the file
    format it came from, which says whether its axes are anatomical).

    Examples
    --------
    >>> import voxray
    >>> from voxray.viewer.frames import describe
    >>> describe("ball", voxray.phantoms.ball(8)).info["shape"]
    [8, 8, 8]
    """
    from voxray.transfer import PRESETS, auto_transfer_function, preset, robust_range

    lo, hi = vol.value_range()
    data = np.asarray(vol.data)
    stride = max(1, round((data.size / 2e6) ** (1 / 3)))
    sub = data[::stride, ::stride, ::stride].astype(np.float64).ravel()
    sub = sub[np.isfinite(sub)]
    counts, edges = np.histogram(sub, bins=128, range=(lo, hi if hi > lo else lo + 1))
    rr = robust_range(data)
    presets = {}
    for name in PRESETS:
        tf = auto_transfer_function(vol) if name == "auto" else preset(name, rr if name in ("mr", "grey") else None)
        presets[name] = [list(p) for p in tf.points]
    corners = np.array(vol.box_corners())
    info = {
        "type": "info",
        "name": str(key),
        "shape": list(vol.shape),
        "spacing": list(vol.spacing),
        "dtype": str(vol.dtype),
        "range": [lo, hi],
        "robust_range": list(rr),
        "histogram": {"counts": counts.tolist(), "edges": edges.tolist()},
        "center": [float(c) for c in vol.center],
        "radius": float(np.linalg.norm(corners - vol.center, axis=1).max()),
        "bounds": [float(corners[:, a].min()) for a in range(3)] + [float(corners[:, a].max()) for a in range(3)],
        "presets": presets,
        "medical": kind in _MEDICAL,
        "orientation": vol.orientation_code(),
        "affine": vol.affine.tolist(),
    }
    return Loaded(key=key, volume=vol, medical=kind in _MEDICAL, info=info)


def load(key: str, path_for_load, frame: int | None = None) -> Loaded:
    """Load ``path_for_load`` (a path or ``sample:NAME``; of a series, ``frame``, by default
    the first) and describe it for the page (``frames``: how many the series has)."""
    import re

    import voxray
    from voxray._errors import ReadError
    from voxray.io import format_of

    frames = 1
    try:
        vol = voxray.load(path_for_load, frame=frame)
    except ReadError as e:
        m = re.search(r"a (?:4D )?series of (\d+) (?:frames|time points)", str(e))
        if frame is not None or not m:
            raise
        frames, frame = int(m.group(1)), 0
        vol = voxray.load(path_for_load, frame=0)
    if frame is not None and frames == 1:
        from voxray.io.nifti import nifti_frames

        frames = nifti_frames(path_for_load) if format_of(path_for_load) == "nifti" else frames
    kind = format_of(path_for_load)
    loaded = describe(key, vol, kind)
    if frame is not None:
        loaded.info["frames"], loaded.info["frame"] = frames, int(frame)
    coarse, coarse_level = None, 0
    if kind == "zarr":
        from voxray.io.zarr_io import zarr_levels

        levels = zarr_levels(path_for_load)
        # The finest level at most COARSE_SIDE voxels on a side (else the coarsest there is).
        for k, shape in enumerate(levels[1:], 1):
            coarse_level = k
            if max(shape) <= COARSE_SIDE:
                break
        if coarse_level:
            coarse = voxray.load(path_for_load, level=coarse_level)
            loaded.info["levels"] = [list(s) for s in levels]
    loaded.coarse, loaded.coarse_level = coarse, coarse_level
    return loaded


def scene_for(loaded: Loaded, request: dict) -> Scene:
    """The scene of a render request: the client's fields over the volume's key."""
    d = dict(request)
    d["volume"] = loaded.key
    d.pop("voxray_scene", None)
    return Scene.from_dict(d)


def _size(size, scale=1.0) -> tuple[int, int]:
    try:
        if isinstance(size, (str, bytes)) or any(isinstance(v, (bool, str)) for v in size):
            raise TypeError
        w, h = (int(v) for v in size)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"invalid parameter `size`: must be [width, height] in pixels, got "
                             f"{str(size)[:40]!r}") from None
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise ParameterError(f"invalid parameter `size`: each side must be 1 to {MAX_SIDE}, got {w}x{h}")
    return max(1, round(w * scale)), max(1, round(h * scale))


def frame(loaded: Loaded, request: dict, interactive: bool, threads: int | None = None,
          cancel=None, figure: bool = False, volumes: dict | None = None) -> tuple[dict, bytes]:
    """Render the 3D view: (metadata, PNG). Interactive frames are smaller, with a larger step;
    ``cancel`` (a :class:`voxray.Cancel`) stops the render; ``figure`` draws the colorbar
    (projections), the scale bar (orthographic) and the triad on full frames."""
    scene = scene_for(loaded, request)
    t0 = time.perf_counter()
    size = _size(scene.size, INTERACTIVE_SCALE if interactive else 1.0)
    overrides = {"threads": threads, "cancel": cancel, "max_samples": MAX_SAMPLES}
    volume, level = loaded.volume, 0
    if interactive and loaded.coarse is not None:
        # Level of detail: the coarser level, at its own default step.
        volume, level = loaded.coarse, loaded.coarse_level
        overrides["step"] = scene.step if scene.step is not None else 0.5 * min(volume.spacing)
    elif interactive:
        base = scene.step if scene.step is not None else 0.5 * min(volume.spacing)
        overrides["step"] = base * INTERACTIVE_STEP
    name = scene.transfer_function.get("preset")
    if scene.mode in ("dvr", "iso") and name in ("mr", "grey", "auto"):
        # The presets that follow the data, taken once at load, not on every frame (the coarse
        # level of detail then keeps the full volume's, too).
        from voxray.transfer import TransferFunction

        overrides["transfer_function"] = TransferFunction([tuple(p) for p in loaded.info["presets"][name]])
    img = scene.render(volume=volume, size=size, volumes=volumes or {}, **overrides)
    pixels = img.to_uint8(**scene.png_args())
    if figure and not interactive:
        from voxray.figure import annotate

        args = scene.png_args()
        pixels, _ = annotate(pixels, img, colorbar=scene.mode not in ("dvr", "iso"), window=args.get("window"),
                             level=args.get("level"), colormap=args.get("colormap"),
                             scale_bar=not img.camera.get("perspective"), triad=True, medical=loaded.medical,
                             units="mm" if loaded.medical else "")
    render_ms = (time.perf_counter() - t0) * 1e3
    data = png_bytes(pixels)
    cam = img.camera
    meta = {
        "type": "frame",
        "width": size[0],
        "height": size[1],
        "interactive": interactive,
        "level": level,
        "render_ms": render_ms,
        "total_ms": (time.perf_counter() - t0) * 1e3,
        "pixel": cam["pixel"] * (scene.size[0] / size[0]),
        "camera": {k: (list(map(float, v)) if isinstance(v, (list, tuple, np.ndarray)) else v)
                   for k, v in cam.items()},
    }
    if loaded.medical:
        meta["labels"] = edge_labels(cam["right"], cam["up"])
    return meta, data


def pick(loaded: Loaded, request: dict, row: float, col: float, cancel=None, volumes: dict | None = None) -> dict:
    """The world point under pixel ``(row, col)`` of the full-size view: the first sample past
    half opacity (DVR), the surface (iso), or the maximum along the ray (the projections)."""
    scene = scene_for(loaded, request)
    w, h = _size(scene.size)
    if not (math.isfinite(row) and math.isfinite(col) and 0 <= row < h and 0 <= col < w):
        raise ParameterError(f"invalid parameter `pick`: pixel ({row}, {col}) is outside the {w}x{h} view")
    limits = {"cancel": cancel, "max_samples": MAX_SAMPLES}
    if scene.mode in ("dvr", "iso"):
        img = scene.render(volume=loaded.volume, box=False, volumes=volumes or {}, **limits)
    else:
        img = scene.with_(mode="mip").render(volume=loaded.volume, depth=True, **limits)
    p = img.world_point(int(row), int(col))
    if p is None:
        return {"type": "pick", "world": None, "voxel": None}
    vox = np.linalg.solve(loaded.volume.affine[:3, :3], np.asarray(p) - loaded.volume.origin)  # (i, j, k)
    return {"type": "pick", "world": [float(v) for v in p], "voxel": [float(vox[2]), float(vox[1]), float(vox[0])],
            "labels": labels_at(scene, np.asarray(p), volumes or {})}


def labels_at(scene: Scene, world: np.ndarray, volumes: dict) -> list[dict]:
    """The label under world point ``world`` in each label layer of ``scene`` (nearest voxel)."""
    from voxray.labels import default_label_table

    out = []
    for i, e in enumerate(scene.layers):
        vol = volumes.get(e.get("volume"))
        if e.get("labels") is None or vol is None:
            continue
        ijk = np.round(np.linalg.solve(vol.affine[:3, :3], world - np.asarray(vol.origin))).astype(int)
        inside = all(0 <= ijk[a] < vol.dims[a] for a in range(3))
        value = int(vol.data[ijk[2], ijk[1], ijk[0]]) if inside else 0
        table = volumes.get(e["labels"]) if e["labels"] != "default" else None
        entry = table[value] if table is not None and value in table else default_label_table([value])[value]
        out.append({"layer": i, "value": value, "name": entry.name if value else ""})
    return out


AXES = {"z": 0, "y": 1, "x": 2}


def _number(value, name: str) -> float:
    try:
        if isinstance(value, (bool, str)):
            raise TypeError
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"invalid parameter `{name}`: must be a number, got {str(value)[:40]!r}") from None


def handle(loaded: Loaded, msg: dict, threads: int | None = None, cancel=None,
           volumes: dict | None = None) -> tuple[dict, bytes | None]:
    """Answer one request of the render protocol (``render``, ``slice``, ``pick`` or ``roi``, as
    the viewer's page and the notebook widget send them): the reply's metadata and its PNG (None
    for a pick or region statistics). The server and the widget both answer through this;
    ``volumes`` holds the layers the client added (see :func:`add_layer`).

    Examples
    --------
    >>> import voxray
    >>> from voxray.viewer.frames import describe, handle
    >>> loaded = describe("ball", voxray.phantoms.ball(8))
    >>> meta, png = handle(loaded, {"type": "render", "id": 1, "scene": {"mode": "mip", "size": [16, 16]}})
    >>> meta["type"], meta["id"], png[:4]
    ('frame', 1, b'\\x89PNG')
    """
    kind = msg.get("type")
    if kind == "render":
        meta, data = frame(loaded, msg.get("scene") or {}, bool(msg.get("interactive")), threads, cancel,
                           figure=bool(msg.get("figure")), volumes=volumes)
    elif kind == "slice":
        meta, data = slice_view(loaded, msg.get("axis"), msg.get("index", 0), msg.get("window"), msg.get("level"),
                                msg.get("colormap"), msg.get("contours") or (), msg.get("layers") or (), volumes)
    elif kind == "pick":
        row, col = _number(msg.get("row", -1), "row"), _number(msg.get("col", -1), "col")
        meta, data = pick(loaded, msg.get("scene") or {}, row, col, cancel, volumes), None
    elif kind == "roi":
        from voxray.measure import roi_stats

        if msg.get("box") is not None:
            stats = roi_stats(loaded.volume, box=msg["box"])
        else:
            stats = roi_stats(loaded.volume, centre=msg.get("centre"), radius=msg.get("radius"))
        meta, data = {"type": "roi", **{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                        for k, v in stats.items()}}, None
    else:
        raise ParameterError(f"invalid parameter `type`: unknown request {str(kind)[:40]!r} "
                             "(render, slice, pick or roi)")
    meta["id"] = msg.get("id")
    return meta, data


def slice_view(loaded: Loaded, axis: str, index: int, window=None, level=None, colormap=None,
               contours=(), layers=(), volumes: dict | None = None) -> tuple[dict, bytes]:
    """An axis-aligned slice as PNG, with contour polylines in pixel coordinates and the
    mappings between its pixels and voxel indices ``(z, y, x)``."""
    import voxray
    from voxray.colormaps import apply_colormap

    if axis not in AXES:
        raise ParameterError(f"invalid parameter `axis`: must be one of z, y, x, got {axis!r}")
    vol = loaded.volume
    n = vol.shape[AXES[axis]]
    try:
        if isinstance(index, (bool, str)):
            raise TypeError
        index = int(index)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"invalid parameter `index`: must be an integer, got {str(index)[:40]!r}") from None
    index = min(max(index, 0), n - 1)
    sl = voxray.slice(vol, axis=axis, index=index)
    both = window is not None and level is not None
    if layers:
        # The overlays and labels over the grey base, each read on this slice's plane.
        from voxray.layers import Layer, slice_layers

        lo_hi = (level - window / 2, level + window / 2) if both and window > 0 else None
        scene = Scene.from_dict({"volume": loaded.key, "mode": "dvr", "layers": list(layers)})
        extra = scene.layer_objects(vol, volumes or {})[1:]
        rgb = slice_layers([Layer(vol, colormap=colormap or "gray", window=lo_hi), *extra], axis=axis, index=index)
        pixels = np.round(rgb * 255).astype(np.uint8)
    else:
        pixels = apply_colormap(sl.values, colormap or "gray", window if both else None, level if both else None,
                                mask=np.isfinite(sl.values))
    h, w = sl.values.shape
    # pixel (col, row) -> world -> voxel (i, j, k), then reordered to (z, y, x).
    px, py = sl.pixel_size
    origin_world = sl.centre + (0.5 - w / 2) * px * sl.right - (0.5 - h / 2) * py * sl.up
    lin = vol.affine[:3, :3]
    to_vox = np.linalg.inv(lin)
    a_col = to_vox @ (px * np.asarray(sl.right))
    a_row = to_vox @ (-py * np.asarray(sl.up))
    a0 = to_vox @ (origin_world - np.asarray(vol.origin))
    pix_to_vox = np.stack([a_col, a_row, a0], axis=1)[::-1]  # rows z, y, x over [col, row, 1]
    right, up, aspect = np.asarray(sl.right, float), np.asarray(sl.up, float), py / px
    if loaded.medical:
        # Shown as radiologists read it, whatever order the file keeps its voxels in.
        pixels, to_old, right, up, aspect = orient_panel(pixels, right, up, aspect)
        pix_to_vox = pix_to_vox @ to_old
        h, w = pixels.shape[:2]
    else:
        to_old = np.eye(3)
    m = pix_to_vox[:, :2]
    vox_to_pix = np.linalg.pinv(m)  # (2, 3): [col, row] from (voxel - offset)
    lines = []
    levels = [float(v) for v in contours if v is not None and math.isfinite(float(v))]
    if levels:
        from_old = np.linalg.inv(to_old)
        for c in voxray.contours(sl, levels):
            pts = np.asarray(c.points)[:, ::-1]  # (col, row) of the slice as cut
            pts = (np.c_[pts, np.ones(len(pts))] @ from_old.T)[:, :2]
            lines.append({"level": c.level, "closed": bool(c.closed), "points": np.round(pts, 2).tolist()})
    meta = {
        "type": "slice",
        "axis": axis,
        "index": index,
        "count": n,
        "width": w,
        "height": h,
        "aspect": aspect,
        "pixel_to_voxel": pix_to_vox.tolist(),
        "voxel_to_pixel": {"matrix": vox_to_pix.tolist(), "offset": pix_to_vox[:, 2].tolist()},
        "contours": lines,
    }
    if loaded.medical:
        meta["labels"] = edge_labels(right, up)
        meta["plane"] = _plane_name(np.cross(right, up))
    return meta, png_bytes(pixels)


#: Screen right and up of each plane in the RAS+ world, as radiologists read it: axial from the
#: feet and coronal from the front (the patient's right on the screen's left), sagittal with
#: the face to the left; superior up in coronal and sagittal, anterior up in axial.
PANEL_AXES = {"sagittal": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
              "coronal": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
              "axial": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0))}


def _plane_name(normal) -> str:
    return ("sagittal", "coronal", "axial")[int(np.argmax(np.abs(np.asarray(normal, float))))]


def orient_panel(pixels: np.ndarray, right, up, aspect: float):
    """A slice image turned and flipped (whole pixels, no resampling) so that its columns run
    nearest the plane's screen right and its rows nearest its screen down (:data:`PANEL_AXES`).
    Returns the image, the map from its pixel ``[col, row, 1]`` to the slice's as cut, its
    right and up world directions and its pixel aspect (height over width).

    Examples
    --------
    >>> import numpy as np
    >>> from voxray.viewer.frames import orient_panel
    >>> img = np.arange(6).reshape(2, 3)  # a coronal slice cut with +x right and -z up
    >>> out, to_old, right, up, aspect = orient_panel(img, (1, 0, 0), (0, 0, -1), 1.0)
    >>> out.tolist(), right.tolist(), up.tolist()
    ([[5, 4, 3], [2, 1, 0]], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    """
    right, up = np.asarray(right, float), np.asarray(up, float)
    want_right, want_up = (np.asarray(v) for v in PANEL_AXES[_plane_name(np.cross(right, up))])
    h, w = pixels.shape[:2]
    # [col, row, 1] of the slice as cut from those of the shown image.
    to_old = np.eye(3)
    if abs(right @ want_up) > abs(right @ want_right):
        # The columns run up the screen: transpose (new columns along the old rows).
        pixels = pixels.swapaxes(0, 1)
        right, up = -up, -right
        to_old = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, 1]]) @ to_old
        aspect = 1 / aspect
        h, w = w, h
    if right @ want_right < 0:
        pixels = pixels[:, ::-1]
        right = -right
        to_old = to_old @ np.array([[-1.0, 0, w - 1], [0, 1, 0], [0, 0, 1]])
    if up @ want_up < 0:
        pixels = pixels[::-1]
        up = -up
        to_old = to_old @ np.array([[1.0, 0, 0], [0, -1, h - 1], [0, 0, 1]])
    return np.ascontiguousarray(pixels), to_old, right + 0.0, up + 0.0, aspect


def add_layer(key: str, vol, kind: str, table=None) -> dict:
    """What the page shows of a layer it added: its key, kind, value range and, for a label
    map, its labels (value, name, colour) from ``table`` (or distinct default colours)."""
    from voxray.layers import Layer, label_list
    from voxray.transfer import robust_range

    if kind not in ("overlay", "labels"):
        raise ParameterError(f"invalid parameter `kind`: a layer is an overlay or labels, got {str(kind)[:40]!r}")
    lo, hi = vol.value_range()
    reply = {"type": "layer", "key": key, "kind": kind, "range": [float(lo), float(hi)],
             "robust_range": [float(v) for v in robust_range(vol.data)], "shape": list(vol.shape)}
    if kind == "labels":
        reply["labels"] = label_list(Layer(vol, labels=table if table is not None else "default"))
    return reply


def mesh_ply(loaded: Loaded, level: float) -> bytes:
    """The isosurface at ``level`` as binary PLY."""
    import os
    import tempfile

    import voxray

    mesh = voxray.isosurface(loaded.volume, float(level))
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "mesh.ply")
        mesh.save(path)
        with open(path, "rb") as f:
            return f.read()
