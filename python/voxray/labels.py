"""Label maps: integer volumes whose values are categories (a segmentation, an atlas).

Colour tables from ITK-SNAP label files, FreeSurfer ``LUT.txt`` and NiiVue's JSON; a default
table of distinct colours; per-label statistics (voxels, volume, bounding box, centroid) and
per-label surfaces, watertight each, neighbouring labels sharing their boundary vertices
exactly.
"""

from __future__ import annotations

import json
import os
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from voxray._errors import ParameterError, ReadError
from voxray.volume import Volume

__all__ = ["Label", "LabelTable", "read_label_table", "default_label_table", "label_stats", "label_meshes",
           "save_label_meshes", "label_transfer_function"]

#: Label values a label map may hold (refused beyond, as an allocation sized from data).
MAX_LABEL = 1 << 24


@dataclass(frozen=True)
class Label:
    """One entry of a colour table."""

    name: str
    color: tuple[float, float, float]  # 0..1
    opacity: float = 1.0
    visible: bool = True


@dataclass
class LabelTable:
    """Label value -> :class:`Label`.

    Examples
    --------
    >>> from voxray.labels import default_label_table
    >>> t = default_label_table([0, 1, 2])
    >>> t[1].name, t[0].visible
    ('1', False)
    """

    labels: dict[int, Label] = field(default_factory=dict)

    def __getitem__(self, value: int) -> Label:
        return self.labels[int(value)]

    def __contains__(self, value: int) -> bool:
        return int(value) in self.labels

    def __len__(self) -> int:
        return len(self.labels)


def _problem(path, line_no: int | None, message: str) -> ReadError:
    where = f" line {line_no}" if line_no else ""
    return ReadError(f"cannot read {str(path)!r}{where}: {message}")


def _read_niivue(path: Path, text: str) -> LabelTable:
    try:
        d = json.loads(text)
    except ValueError as e:
        raise _problem(path, None, f"not JSON ({e})") from None
    if not isinstance(d, dict) or not all(isinstance(d.get(k), list) for k in ("R", "G", "B")):
        raise _problem(path, None, "a NiiVue colour table has arrays R, G, B (and labels)")
    n = len(d["R"])
    if len(d["G"]) != n or len(d["B"]) != n or n > MAX_LABEL:
        raise _problem(path, None, "arrays R, G and B must have one length (at most 2^24)")
    names = d.get("labels") or [str(i) for i in range(n)]
    alpha = d.get("A")
    values = d.get("I") or list(range(n))
    out = {}
    for k in range(n):
        try:
            rgb = tuple(float(d[c][k]) / 255 for c in "RGB")
            a = 1.0 if alpha is None else float(alpha[k]) / 255
            out[int(values[k])] = Label(str(names[k]) if k < len(names) else str(values[k]), rgb, a, a > 0)
        except (TypeError, ValueError, IndexError):
            raise _problem(path, None, f"entry {k} is not numbers") from None
    # NiiVue's index 0 is the background, shown clear.
    if 0 in out and alpha is None:
        out[0] = Label(out[0].name, out[0].color, 0.0, False)
    return LabelTable(out)


def _read_text(path: Path, text: str) -> LabelTable:
    out = {}
    for no, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            parts = shlex.split(line)
        except ValueError:
            raise _problem(path, no, "unbalanced quotes") from None
        try:
            if len(parts) == 8 and parts[7]:  # ITK-SNAP: IDX R G B A VIS MSH "LABEL"
                value = int(parts[0])
                rgb = tuple(int(v) / 255 for v in parts[1:4])
                alpha, visible = float(parts[4]), parts[5] != "0"
                out[value] = Label(parts[7], rgb, alpha, visible and alpha > 0)
            elif len(parts) == 6 and re.fullmatch(r"-?\d+", parts[0]):  # FreeSurfer: No. Name R G B A
                value = int(parts[0])
                rgb = tuple(int(v) / 255 for v in parts[2:5])
                # FreeSurfer's fourth number is transparency (0 = opaque).
                alpha = 1 - int(parts[5]) / 255
                out[value] = Label(parts[1], rgb, alpha, value != 0)
            else:
                raise ValueError
        except ValueError:
            raise _problem(path, no, "not an ITK-SNAP label line (IDX R G B A VIS MSH \"NAME\") nor a FreeSurfer "
                           "LUT line (No. Name R G B A)") from None
        if not 0 <= value < MAX_LABEL:
            raise _problem(path, no, f"label {value} is outside 0 to 2^24")
    if not out:
        raise _problem(path, None, "no labels in it")
    return LabelTable(out)


def read_label_table(path: str | os.PathLike) -> LabelTable:
    """A colour table from an ITK-SNAP label description file, a FreeSurfer ``LUT.txt`` or
    NiiVue's JSON (arrays ``R``, ``G``, ``B``, optional ``A``, ``I`` and ``labels``).

    Examples
    --------
    >>> import os, tempfile
    >>> from voxray.labels import read_label_table
    >>> p = os.path.join(tempfile.mkdtemp(), "lut.txt")
    >>> _ = open(p, "w").write('0 Unknown 0 0 0 0\\n17 Left-Hippocampus 220 216 20 0\\n')
    >>> t = read_label_table(p)
    >>> t[17].name, t[17].color[0]
    ('Left-Hippocampus', 0.8627450980392157)
    """
    p = Path(path)
    try:
        text = p.read_text(errors="strict")
    except OSError as e:
        raise ReadError(f"cannot read {str(path)!r}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ReadError(f"cannot read {str(path)!r}: not a text colour table") from None
    if len(text) > 64 << 20:
        raise ReadError(f"cannot read {str(path)!r}: {len(text)} characters is too large for a colour table")
    return _read_niivue(p, text) if text.lstrip().startswith("{") else _read_text(p, text)


def default_label_table(values) -> LabelTable:
    """Distinct colours for ``values`` (hues a golden angle apart, alternating lightness); 0 is
    the background, clear.

    Examples
    --------
    >>> from voxray.labels import default_label_table
    >>> t = default_label_table([0, 5, 9])
    >>> t[5].color != t[9].color
    True
    """
    import colorsys

    out = {}
    for v in sorted(int(x) for x in values):
        if v == 0:
            out[0] = Label("background", (0.0, 0.0, 0.0), 0.0, False)
            continue
        h = (v * 0.618033988749895) % 1.0
        light = 0.5 if v % 2 else 0.65
        out[v] = Label(str(v), tuple(float(c) for c in colorsys.hls_to_rgb(h, light, 0.75)), 1.0, True)
    return LabelTable(out)


def label_transfer_function(table: LabelTable, values, opacity: float | None = None):
    """A transfer function that shows each label of ``values`` in its table colour and opacity
    (``opacity`` overrides every visible label's; hidden labels and 0 are clear), for a DVR
    with ``interpolation="nearest"`` (label numbers are never interpolated): a plateau of the
    label's colour over ``value -+ 0.25``, so that exact label values read exactly it.
    Labels missing from the table get the default colours.

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray.labels import default_label_table, label_transfer_function
    >>> tf = label_transfer_function(default_label_table([0, 1, 2]), [0, 1, 2])
    >>> [p[0] for p in tf.points]
    [-0.25, 0.25, 0.75, 1.25, 1.75, 2.25]
    """
    from voxray.transfer import TransferFunction

    vals = sorted({int(v) for v in values})
    if not vals:
        raise ParameterError("invalid parameter `values`: no label values")
    fallback = default_label_table(vals)
    points = []
    for v in vals:
        lab = table[v] if v in table else fallback[v]
        a = 0.0 if (v == 0 or not lab.visible) else (lab.opacity if opacity is None else float(opacity))
        rgb = lab.color
        points.append((v - 0.25, *rgb, a))
        points.append((v + 0.25, *rgb, a))
    return TransferFunction(points)


def _labels_of(volume: Volume) -> np.ndarray:
    data = volume.data
    if data.dtype.kind not in "ui":
        if data.dtype.kind == "f" and np.array_equal(data, np.round(data)):
            data = data.astype(np.int64)
        else:
            raise ParameterError("invalid parameter `volume`: a label map holds whole numbers; this one has "
                                 f"values of type {data.dtype} with fractions")
    if data.size and (int(data.min()) < 0 or int(data.max()) >= MAX_LABEL):
        raise ParameterError(f"invalid parameter `volume`: label values must be 0 to 2^24, got "
                             f"{int(data.min())} .. {int(data.max())}")
    return data


def label_stats(volume: Volume, table: LabelTable | None = None) -> list[dict]:
    """Per label present (0, the background, left out): ``label``, ``name``, ``voxels``,
    ``volume`` (world units cubed), the index bounding box ``bbox`` (``(z0, z1, y0, y1, x0,
    x1)``, ends included) and ``centroid`` (world ``(x, y, z)`` of the voxel centres' mean).

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray.labels import label_stats
    >>> seg = np.zeros((4, 4, 4), np.uint8); seg[1:3, 1:3, 1:3] = 7
    >>> s = label_stats(voxray.Volume(seg, spacing=(2, 1, 1)))
    >>> s[0]["label"], s[0]["voxels"], s[0]["volume"], s[0]["centroid"]
    (7, 8, 16.0, (1.5, 1.5, 3.0))
    """
    from scipy import ndimage

    data = _labels_of(volume)
    flat = data.ravel().astype(np.int64)
    counts = np.bincount(flat)
    present = [int(v) for v in np.flatnonzero(counts) if v != 0]
    voxel_volume = abs(float(np.linalg.det(volume.affine[:3, :3])))
    idx = np.indices(data.shape).reshape(3, -1)  # (z, y, x) per voxel
    sums = [np.bincount(flat, weights=idx[a].astype(np.float64), minlength=len(counts)) for a in range(3)]
    boxes = ndimage.find_objects(data.astype(np.int32)) if present else []
    out = []
    for v in present:
        zyx = np.array([sums[a][v] / counts[v] for a in range(3)])
        world = volume.index_to_world(zyx[::-1])
        sl = boxes[v - 1]
        name = table[v].name if table is not None and v in table else str(v)
        out.append({"label": v, "name": name, "voxels": int(counts[v]), "volume": float(counts[v] * voxel_volume),
                    "bbox": tuple(int(x) for s in sl for x in (s.start, s.stop - 1)),
                    "centroid": tuple(float(c) for c in world)})
    return out


def label_meshes(volume: Volume, labels=None, *, threads: int | None = None) -> dict:
    """One watertight surface per label: marching cubes of the label's indicator (1 inside, 0
    outside, one voxel of 0 around the volume) at 0.5. Where two labels meet, both surfaces put
    their vertices at the midpoints of the same voxel edges, computed the same way: neighbouring
    labels share their boundary vertices exactly. Each label is meshed over its own bounding box
    only (in index space, then placed by the volume's geometry).

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray.labels import label_meshes
    >>> seg = np.zeros((6, 6, 8), np.uint8); seg[1:5, 1:5, 1:4] = 1; seg[1:5, 1:5, 4:7] = 2
    >>> meshes = label_meshes(voxray.Volume(seg))
    >>> sorted(meshes), all(m.stats().watertight for m in meshes.values())
    ([1, 2], True)
    """
    from voxray import _core
    from voxray._execution import execution_args
    from voxray.mesh import Mesh
    from scipy import ndimage

    data = _labels_of(volume)
    present = [int(v) for v in np.unique(data) if v != 0]
    if labels is not None:
        wanted = {int(v) for v in labels}
        missing = sorted(wanted - set(present))
        if missing:
            raise ParameterError(f"invalid parameter `labels`: {missing[:5]} not in the label map")
        present = [v for v in present if v in wanted]
    boxes = ndimage.find_objects(data.astype(np.int32))
    aff = volume.affine
    out = {}
    for v in present:
        sl = boxes[v - 1]
        lo = np.array([s.start for s in sl])  # (z, y, x)
        block = np.pad((data[sl] == v).astype(np.uint8), 1)
        ind = Volume(block)  # index space of the padded block
        verts, normals, faces = _core.isosurface(ind._core(), 0.5, execution_args(threads, None), 1 << 28)
        # Back to the whole volume's index space (exact: whole and half voxel shifts), then
        # one placement for every label: equal index points give equal world points.
        ijk = verts + (lo[::-1] - 1).astype(np.float64)
        world = ijk @ aff[:3, :3].T + aff[:3, 3]
        lin = aff[:3, :3]
        n = normals.astype(np.float64) @ np.linalg.inv(lin)  # gradients: index -> world
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
        out[v] = Mesh(world, n.astype(np.float32), faces).merged(grid=volume)
    return out


def save_label_meshes(meshes: dict, path: str | os.PathLike, table: LabelTable | None = None) -> list[Path]:
    """Write per-label meshes: a folder (a path without a suffix) of ``label_<value>_<name>.ply``
    files, or one ``.ply`` / ``.obj`` / ``.stl`` holding them all (PLY: a ``label`` value per
    vertex; each label's surface has vertices of its own).

    Examples
    --------
    >>> import os, tempfile, numpy as np, voxray
    >>> from voxray.labels import label_meshes, save_label_meshes
    >>> seg = np.zeros((6, 6, 6), np.uint8); seg[1:5, 1:5, 1:5] = 3
    >>> paths = save_label_meshes(label_meshes(voxray.Volume(seg)), os.path.join(tempfile.mkdtemp(), "seg"))
    >>> [p.name for p in paths]
    ['label_3.ply']
    """
    from voxray.image import all_or_nothing, atomic_write

    p = Path(path)
    if p.suffix == "":
        p.mkdir(parents=True, exist_ok=True)
        written = []
        with all_or_nothing():
            for v, m in sorted(meshes.items()):
                name = table[v].name if table is not None and v in table and table[v].name != str(v) else ""
                safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")[:60]
                written.append(m.save(p / (f"label_{v}_{safe}.ply" if safe else f"label_{v}.ply")))
        return written
    if p.suffix.lower() not in (".ply", ".obj", ".stl"):
        raise ParameterError(f"invalid parameter `output`: {p.name!r}: write .ply, .obj, .stl or a folder")
    if not meshes:
        raise ParameterError("invalid parameter `labels`: no label to mesh")
    from voxray.mesh import Mesh

    verts, normals, faces, start = [], [], [], 0
    for v, m in sorted(meshes.items()):
        verts.append(m.vertices)
        normals.append(m.normals)
        faces.append(m.faces.astype(np.int64) + start)
        start += len(m.vertices)
    v, n, f = np.concatenate(verts), np.concatenate(normals), np.concatenate(faces)
    if p.suffix.lower() != ".ply":
        return [Mesh(v, n, f.astype(np.uint32)).save(p)]
    # The label rides on the vertices (each label's surface has its own): readers that know only
    # triangle lists (meshio) still read the file.
    labels = np.concatenate([np.full(len(m.vertices), k, np.int32) for k, m in sorted(meshes.items())])
    header = ("ply\nformat binary_little_endian 1.0\ncomment voxray per-label surfaces\n"
              f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
              "property float nx\nproperty float ny\nproperty float nz\nproperty int label\n"
              f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    vrec = np.empty(len(v), dtype=[("p", "<f8", 3), ("n", "<f4", 3), ("label", "<i4")])
    vrec["p"], vrec["n"], vrec["label"] = v, n, labels
    frec = np.empty(len(f), dtype=[("k", "u1"), ("i", "<i4", 3)])
    frec["k"], frec["i"] = 3, f

    def write(fh):
        fh.write(header.encode())
        fh.write(vrec.tobytes())
        fh.write(frec.tobytes())

    return [atomic_write(p, write)]
