"""Isosurface meshes: extraction (in the core), statistics and files."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from voxray._errors import ParameterError
from voxray.volume import Volume

__all__ = ["Mesh", "MeshStats", "MeshRender", "isosurface", "render_mesh", "MESH_SUFFIXES"]

#: File types :meth:`Mesh.save` writes.
MESH_SUFFIXES = (".stl", ".ply", ".obj")


@dataclass(frozen=True)
class MeshStats:
    """What :meth:`Mesh.stats` reports."""

    vertices: int
    triangles: int
    area: float
    volume: float
    watertight: bool
    consistently_oriented: bool
    euler_characteristic: int
    components: int

    def __str__(self) -> str:
        return (f"{self.vertices} vertices, {self.triangles} triangles, area {self.area:.6g}, "
                f"enclosed volume {self.volume:.6g}, {'watertight' if self.watertight else 'open'}, "
                f"Euler characteristic {self.euler_characteristic}, {self.components} component(s)")


class Mesh:
    """An indexed triangle mesh in world coordinates ``(x, y, z)``.

    Attributes
    ----------
    vertices : (V, 3) float64 ndarray
        World positions.
    normals : (V, 3) float32 ndarray
        Unit normals from the field's gradient, pointing toward lower values.
    faces : (F, 3) uint32 ndarray
        Triangles, counterclockwise seen from the side the normals point to.

    Examples
    --------
    >>> import voxray
    >>> m = voxray.isosurface(voxray.phantoms.ball(32), 0.5)
    >>> m.stats().watertight
    True
    """

    def __init__(self, vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray) -> None:
        self.vertices = vertices
        self.normals = normals
        self.faces = faces

    def merged(self, grid: Volume | None = None) -> "Mesh":
        """The mesh with vertices at the same position made one, and the triangles that then
        repeat a vertex (zero area: where the field equals the level at a voxel, marching cubes
        puts the vertices of every edge through that voxel on it) dropped. What remains is
        still closed where the mesh was: each dropped triangle took one pair of opposite
        half-edges with it.

        ``grid``: the volume whose marching cubes made the mesh. Two of its vertices can then
        coincide only at a voxel centre (distinct edges share nothing else), so only the
        vertices there are compared; the result is the same as comparing all.

        Examples
        --------
        >>> import numpy as np
        >>> from voxray import Mesh
        >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]], float)
        >>> m = Mesh(v, np.zeros((4, 3), np.float32), np.array([[0, 1, 2], [1, 3, 2]], np.uint32)).merged()
        >>> len(m.vertices), m.faces.tolist()
        (3, [[0, 1, 2]])
        """
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        if len(v) == 0:
            return self
        if grid is None:
            candidates = np.arange(len(v))
        else:
            ijk = (v - np.asarray(grid.origin)) @ np.linalg.inv(grid.affine[:3, :3]).T
            # A whole index (within rounding) on every axis: at a voxel centre.
            candidates = np.flatnonzero((np.abs(ijk - np.round(ijk)) < 1e-6).all(axis=1))
            if len(candidates) < 2:
                return self
        # +0.0 makes -0.0 and 0.0 one key; the rows' bytes are the keys.
        keys = np.ascontiguousarray(v[candidates] + 0.0).view(np.dtype((np.void, 24))).ravel()
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        if len(first) == len(candidates):
            return self
        # Each vertex's representative: the first vertex at its position (itself if unique).
        rep = np.arange(len(v))
        rep[candidates] = candidates[first][inverse.ravel()]
        kept = rep == np.arange(len(v))
        new_index = np.cumsum(kept) - 1
        faces = new_index[rep[np.asarray(self.faces, dtype=np.int64)]]
        keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
        return Mesh(v[kept], np.asarray(self.normals)[kept], faces[keep].astype(np.uint32))

    def boundary_edges(self) -> np.ndarray:
        """The (E, 2) vertex pairs of edges with one triangle only: where the mesh is open.

        Examples
        --------
        >>> import numpy as np
        >>> from voxray import Mesh
        >>> tri = Mesh(np.eye(3), np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32))
        >>> len(tri.boundary_edges())
        3
        """
        f = np.asarray(self.faces, dtype=np.int64)
        if len(f) == 0:
            return np.zeros((0, 2), np.int64)
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        pairs, counts = np.unique(e, axis=0, return_counts=True)
        return pairs[counts == 1]

    def openings(self, volume: Volume) -> str:
        """Why the mesh is open, in one line ("" when it is watertight): whether its open edges
        lie where the object meets the volume's box (then ``isosurface(..., cap=True)`` closes
        it there) or inside the volume.

        Examples
        --------
        >>> import numpy as np, voxray
        >>> cube = voxray.Volume(np.ones((4, 4, 4), np.float32))
        >>> voxray.isosurface(cube, 0.5).openings(cube)
        ''
        >>> half = voxray.Volume(np.pad(np.ones((4, 4, 2), np.float32), ((0, 0), (0, 0), (0, 2))))
        >>> print(voxray.isosurface(half, 0.5).openings(half))
        open: 12 edges, all where the object meets the volume's box (cap=True or --cap closes it there)
        """
        edges = self.boundary_edges()
        if len(edges) == 0:
            return ""
        ids = np.unique(edges)
        inv = np.linalg.inv(volume.affine)
        ijk = (np.c_[self.vertices[ids], np.ones(len(ids))] @ inv.T)[:, :3]
        dims = np.asarray(volume.dims, float)
        tol = 1e-6 * max(1.0, float(dims.max()))
        on_box = np.any((np.abs(ijk) <= tol) | (np.abs(ijk - (dims - 1)) <= tol), axis=1)
        if on_box.all():
            return (f"open: {len(edges)} edges, all where the object meets the volume's box "
                    "(cap=True or --cap closes it there)")
        return f"open: {len(edges)} edges, {int((~on_box).sum())} of their vertices inside the volume"

    def stats(self) -> MeshStats:
        """Vertex and triangle counts, area, enclosed volume, watertightness, Euler
        characteristic and connected components.

        Examples
        --------
        >>> import voxray
        >>> s = voxray.isosurface(voxray.phantoms.ball(32), 0.5).stats()
        >>> s.euler_characteristic, s.components
        (2, 1)
        """
        from voxray import _core

        return MeshStats(**_core.mesh_stats(np.ascontiguousarray(self.vertices, np.float64),
                                            np.ascontiguousarray(self.faces, np.uint32)))

    def save(self, path: str | os.PathLike) -> Path:
        """Write binary STL, binary PLY (with normals) or OBJ (with normals), by suffix,
        through meshio; written under a temporary name and renamed.

        Examples
        --------
        >>> import os, tempfile, voxray
        >>> m = voxray.isosurface(voxray.phantoms.ball(16), 0.5)
        >>> m.save(os.path.join(tempfile.mkdtemp(), "ball.ply")).suffix
        '.ply'
        """
        import meshio

        from voxray.image import atomic_write

        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in MESH_SUFFIXES:
            raise ParameterError(f"invalid parameter `output`: mesh file type {suffix or '(none)'!r} "
                                 f"is not one of {', '.join(MESH_SUFFIXES)}")
        cells = [("triangle", np.asarray(self.faces, dtype=np.int32))]
        n = np.asarray(self.normals, dtype=np.float32)
        if suffix == ".ply":
            point_data = {"nx": n[:, 0], "ny": n[:, 1], "nz": n[:, 2]}
        elif suffix == ".obj":
            point_data = {"obj:vn": n}
        else:
            point_data = {}
        mesh = meshio.Mesh(np.asarray(self.vertices, dtype=np.float64), cells, point_data=point_data)
        fmt = {".stl": "stl", ".ply": "ply", ".obj": "obj"}[suffix]

        def write(f):
            f.close()
            kwargs = {"binary": True} if fmt in ("stl", "ply") else {}
            meshio.write(f.name, mesh, file_format=fmt, **kwargs)

        return atomic_write(path, write)

    def __repr__(self) -> str:
        return f"Mesh({len(self.vertices)} vertices, {len(self.faces)} triangles)"


#: Default of ``isosurface(max_triangles=)``: about 5 GiB of mesh.
MAX_TRIANGLES = 1 << 28


def isosurface(volume: Volume, iso_level: float | None = None, *, threads: int | None = None, execution=None,
               max_triangles: int = MAX_TRIANGLES, cap: bool = False, level: float | None = None) -> Mesh:
    """Extract the surface where ``volume`` crosses ``iso_level`` by marching cubes.

    Parameters
    ----------
    volume : Volume
        The field; its spacing, origin and direction place the mesh in world coordinates.
    iso_level : float, optional
        Default: the middle of the value range.
    threads : int, optional
        Worker threads (default ``$VOXRAY_THREADS`` or all cores); the mesh does not depend on it.
    execution : Execution, optional
        Vector kernels and thread pinning (:class:`voxray.Execution`); the mesh is the same to
        the bit either way.
    max_triangles : int
        Refuse (``LimitError``, after counting, before writing any) a mesh with more
        triangles.
    cap : bool
        Close the surface where the object (the values above the level) meets the volume's
        box, with flat caps on the box faces (half a voxel beyond the outer voxel centres). It
        meshes a float32 copy of the volume one voxel larger on every side.
    level : float, optional
        Deprecated name of ``iso_level``.

    Returns
    -------
    Mesh
        Watertight where the surface closes inside the volume (ambiguous faces are resolved by
        the asymptotic decider, the same way from both sides), consistently oriented, with the
        normals toward lower values, and without zero-area triangles (see :meth:`Mesh.merged`).

    References
    ----------
    W. E. Lorensen and H. E. Cline, "Marching cubes", SIGGRAPH 1987, doi:10.1145/37402.37422.
    G. M. Nielson and B. Hamann, "The asymptotic decider", IEEE Visualization 1991,
    doi:10.1109/VISUAL.1991.175782.

    Examples
    --------
    >>> import voxray
    >>> mesh = voxray.isosurface(voxray.phantoms.ball(32), 0.5)
    >>> len(mesh.faces) > 0
    True
    """
    from voxray import _core
    from voxray._execution import execution_args

    if not isinstance(volume, Volume):
        raise ParameterError(f"invalid parameter `volume`: must be a voxray.Volume, got {type(volume).__name__}")
    if level is not None:
        from voxray.options import deprecated

        deprecated("level", "iso_level")
        iso_level = level if iso_level is None else iso_level
    if iso_level is None:
        lo, hi = volume.value_range()
        iso_level = 0.5 * (lo + hi)
    try:
        level = float(iso_level)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `iso_level`: must be a number, got {iso_level!r}") from None
    if not np.isfinite(level):
        raise ParameterError(f"invalid parameter `iso_level`: must be finite, got {level}")
    if isinstance(max_triangles, bool) or not isinstance(max_triangles, (int, np.integer)) or max_triangles < 1:
        raise ParameterError(f"invalid parameter `max_triangles`: must be a positive integer, got {max_triangles!r}")
    if cap:
        volume = _capped(volume, level)
    # The core has made coincident vertices one already (see Mesh.merged).
    v, n, t = _core.isosurface(volume._core(), level, execution_args(threads, execution), int(max_triangles))
    return Mesh(v, n, t)


def _capped(volume: Volume, level: float) -> Volume:
    """The volume with one more voxel on every side, valued so that the surface leaves each
    boundary voxel above ``level`` exactly half way: on the box face. Each pad voxel mirrors
    its neighbour ``v`` about the level (``2 * level - v``, kept below it); voxels below the
    level are copied, so nothing new appears outside the object."""
    data = np.asarray(volume.data, dtype=np.float32)
    lvl = np.float32(level)
    below = np.nextafter(lvl, np.float32(-np.inf))
    for axis in range(3):
        first = np.take(data, [0], axis=axis)
        last = np.take(data, [-1], axis=axis)
        mirror = lambda v: np.where(v >= lvl, np.minimum(2 * lvl - v, below), v)  # noqa: E731
        data = np.concatenate([mirror(first), data, mirror(last)], axis=axis)
    origin = volume.index_to_world([-1.0, -1.0, -1.0])
    return Volume(np.ascontiguousarray(data), spacing=volume.spacing, origin=tuple(origin),
                  direction=volume.direction)


class MeshRender:
    """A rasterized mesh: premultiplied RGBA, depth, and the camera used.

    Attributes
    ----------
    rgba : (H, W, 4) float32 ndarray
        Premultiplied colour and coverage (alpha 1 where the mesh covers the pixel centre).
    depth : (H, W) float32 ndarray
        Ray parameter of the visible surface (NaN where empty), as in the ray caster.
    camera : dict
        The resolved camera (see :class:`voxray.Image`).
    """

    def __init__(self, rgba, depth, camera, background) -> None:
        self.rgba, self.depth, self.camera, self.background = rgba, depth, camera, background

    def to_uint8(self) -> np.ndarray:
        """(H, W, 3) 8-bit RGB over the background colour."""
        a = self.rgba[..., 3:4]
        rgb = self.rgba[..., :3] + (1 - a) * np.asarray(self.background, dtype=np.float32)
        return np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)

    def save(self, path: str | os.PathLike) -> Path:
        """Write a PNG (8-bit RGB over the background), atomically."""
        from voxray.image import save_array

        if Path(path).suffix.lower() != ".png":
            raise ParameterError("invalid parameter `output`: a mesh render is written as .png")
        return save_array(path, self.depth, self.to_uint8())

    def _repr_png_(self) -> bytes:
        import io

        from PIL import Image as PILImage

        buf = io.BytesIO()
        PILImage.fromarray(self.to_uint8()).save(buf, format="PNG")
        return buf.getvalue()


def render_mesh(
    mesh: Mesh,
    *,
    camera=None,
    size: int | tuple[int, int] = 512,
    volume: Volume | None = None,
    color: tuple[float, float, float] = (0.9, 0.85, 0.75),
    background: tuple[float, float, float] = (0.0, 0.0, 0.0),
    lighting: tuple[float, float, float, float] = (0.15, 0.75, 0.25, 40.0),
    threads: int | None = None,
    execution=None,
    ambient: float | None = None,
    diffuse: float | None = None,
    specular: float | None = None,
    shininess: float | None = None,
) -> MeshRender:
    """Rasterize ``mesh`` with a z-buffer and Gouraud shading under a headlight.

    The camera is the ray caster's: with ``volume`` given, the view is framed on the volume's
    box, so the picture lines up pixel for pixel with ``voxray.render(volume, ...)`` under
    the same camera and size; otherwise on the mesh's bounding box.

    Parameters
    ----------
    mesh : Mesh
        The surface.
    camera : Camera, optional
        As in :func:`voxray.render`.
    size : int or (width, height)
        Image size in pixels.
    volume : Volume, optional
        Frame the view on this volume's box.
    color, background : (3,) sequence of float
        Surface and background colours.
    lighting : (ambient, diffuse, specular, shininess)
        Blinn-Phong weights, as :func:`voxray.render` takes them.
    threads : int, optional
        Worker threads.
    execution : Execution, optional
        Thread pinning (:class:`voxray.Execution`).
    ambient, diffuse, specular, shininess : float, optional
        Deprecated: the four parts of ``lighting``.

    Examples
    --------
    >>> import voxray
    >>> ball = voxray.phantoms.ball(32)
    >>> pic = voxray.render_mesh(voxray.isosurface(ball, 0.5), volume=ball, size=64)
    >>> pic.to_uint8().shape
    (64, 64, 3)
    """
    from voxray import _core
    from voxray.camera import Camera
    from voxray._execution import execution_args
    from voxray.render import _size

    if not isinstance(mesh, Mesh):
        raise ParameterError(f"invalid parameter `mesh`: must be a voxray.Mesh, got {type(mesh).__name__}")
    camera = Camera() if camera is None else camera
    w, h = _size(size)
    old = {"ambient": ambient, "diffuse": diffuse, "specular": specular, "shininess": shininess}
    if any(v is not None for v in old.values()):
        from voxray.options import deprecated

        deprecated(", ".join(k for k, v in old.items() if v is not None), "lighting")
        lighting = tuple(v if v is not None else d for v, d in zip(old.values(), lighting))
    try:
        weights = tuple(float(v) for v in lighting)
    except (TypeError, ValueError):
        weights = ()
    if len(weights) != 4 or not all(np.isfinite(weights)) or min(weights) < 0:
        raise ParameterError(f"invalid parameter `lighting`: must be (ambient, diffuse, specular, shininess) >= 0, "
                             f"got {lighting!r}")
    if volume is not None:
        corners = volume.box_corners()
    elif len(mesh.vertices):
        lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
        corners = [(x, y, z) for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    else:
        corners = [(float(x), float(y), float(z)) for z in (0, 1) for y in (0, 1) for x in (0, 1)]
    rgba, depth, cam = _core.render_mesh(
        np.ascontiguousarray(mesh.vertices, np.float64), np.ascontiguousarray(mesh.normals, np.float32),
        np.ascontiguousarray(mesh.faces, np.uint32), corners, camera.framing(corners)._core_args(w, h),
        (tuple(float(c) for c in color), *weights),
        execution_args(threads, execution),
    )
    return MeshRender(rgba, depth, cam, background)
