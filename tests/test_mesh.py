"""Isosurface meshes: analytic areas and volumes, topology, scikit-image as a peer, files."""

from __future__ import annotations

import meshio
import numpy as np
import pytest

import voxray
from voxray import Volume

from test_errors import run_cli


def sdf_volume(shape, f, spacing=(1.0, 1.0, 1.0)):
    """A field sampled at world positions of voxel centres (origin 0)."""
    z, y, x = (np.arange(n) * s for n, s in zip(shape, spacing))
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    return Volume(f(xx, yy, zz).astype(np.float32), spacing=spacing)


def test_ball_area_volume_topology_and_normals():
    r = 20.0
    vol = voxray.phantoms.ball(50, r)
    mesh = voxray.isosurface(vol, 0.5)
    s = mesh.stats()
    assert s.area == pytest.approx(4 * np.pi * r * r, rel=0.01)
    assert s.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.01)
    assert s.watertight and s.consistently_oriented
    assert (s.euler_characteristic, s.components) == (2, 1)
    radial = mesh.vertices - vol.center
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.all(np.sum(radial * mesh.normals, axis=1) > 0.95)  # outward: toward lower values


def test_torus_has_euler_characteristic_zero():
    big, small = 14.0, 5.0
    c = np.array([20.5, 20.5, 12.2])
    vol = sdf_volume((25, 42, 42), lambda x, y, z: small - np.hypot(np.hypot(x - c[0], y - c[1]) - big, z - c[2]))
    s = voxray.isosurface(vol, 0.0).stats()
    assert s.watertight and (s.euler_characteristic, s.components) == (0, 1)
    assert s.area == pytest.approx(4 * np.pi**2 * big * small, rel=0.01)


def test_spacing_1_1_3_makes_the_sphere_the_right_ellipsoid():
    r = 14.0
    k, j, i = np.mgrid[0:36, 0:36, 0:36].astype(np.float64)
    index_sphere = (r - np.sqrt((i - 17.5) ** 2 + (j - 17.5) ** 2 + (k - 17.5) ** 2)).astype(np.float32)
    vol = Volume(index_sphere, spacing=(3.0, 1.0, 1.0))  # z, y, x: slices 3 apart
    mesh = voxray.isosurface(vol, 0.0)
    s = mesh.stats()
    assert s.volume == pytest.approx(4 / 3 * np.pi * r * r * 3 * r, rel=0.01)
    extent = mesh.vertices.max(0) - mesh.vertices.min(0)
    np.testing.assert_allclose(extent, (2 * r, 2 * r, 6 * r), rtol=0.02)


def test_agrees_with_scikit_image():
    from skimage.measure import marching_cubes, mesh_surface_area

    vol = voxray.load("sample:shepp-logan")
    ours = voxray.isosurface(vol, 0.5).stats()
    verts, faces, _, _ = marching_cubes(vol.data, 0.5, spacing=vol.spacing)
    theirs = mesh_surface_area(verts, faces)
    assert ours.area == pytest.approx(theirs, rel=0.005)
    assert ours.watertight


def test_mesh_is_independent_of_threads():
    vol = voxray.load("sample:marschner-lobb")
    a = voxray.isosurface(vol, 0.5, threads=1)
    b = voxray.isosurface(vol, 0.5, threads=2)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)


def _meshes(execution) -> dict:
    """Meshes of random fields of every voxel type under ``execution``."""
    rng = np.random.default_rng(5)
    out = {}
    # Rows of 37, 70 and 129 voxels leave tails after whole vector steps; levels near the types'
    # ends and values equal to the level test the integer cut.
    for dtype, levels in ((np.uint8, (0.0, 99.5, 100.0, 254.5)), (np.uint16, (1000.0, 65534.5)),
                          (np.int16, (-32767.5, 0.0, 32766.0)), (np.float32, (0.25,))):
        for nx in (37, 70, 129):
            if dtype == np.float32:
                data = rng.random((9, 11, nx)).astype(dtype)
                data[2, 3, 5] = np.nan
            else:
                info = np.iinfo(dtype)
                data = rng.integers(info.min, info.max, (9, 11, nx), endpoint=True).astype(dtype)
                data[::3] = np.clip(levels[0] + rng.integers(-1, 2, data[::3].shape), info.min, info.max)
            for level in levels:
                m = voxray.isosurface(voxray.Volume(data, spacing=(1.0, 2.0, 0.5)), level, execution=execution)
                key = f"{np.dtype(dtype).name}-{nx}-{level}"
                out[key + "-v"], out[key + "-n"], out[key + "-f"] = m.vertices, m.normals, m.faces
    return out


def test_vector_row_masks_give_the_portable_mesh():
    """Marching cubes with the vector kernels (AVX2 row masks and POPCNT bit counts, AVX-512
    where the CPU has it) makes exactly the mesh of the portable path: same vertices in the
    same order, normals, triangles, for each voxel type, with rows that leave tails and levels
    at the types' ends."""
    from conftest import needs_cpu
    from voxray import Execution

    needs_cpu("avx2")
    results = {k: _meshes(Execution(kernels=k)) for k in ("auto", "avx2", "portable")}
    nonempty = 0
    for key in results["portable"]:
        for kernels in ("auto", "avx2"):
            np.testing.assert_array_equal(results[kernels][key], results["portable"][key], err_msg=f"{key} {kernels}")
        nonempty += key.endswith("-f") and len(results["portable"][key]) > 0
    assert nonempty >= 20  # most of the fields cross their levels


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".obj"])
def test_mesh_files_read_back_in_meshio(tmp_path, suffix):
    mesh = voxray.isosurface(voxray.phantoms.ball(24), 0.5)
    path = mesh.save(tmp_path / f"m{suffix}")
    back = meshio.read(path)
    tri = back.cells_dict["triangle"]
    if suffix == ".stl":  # STL stores each triangle's corners; compare the triangles' positions
        np.testing.assert_allclose(back.points[tri], mesh.vertices[mesh.faces], atol=1e-4)
    else:
        np.testing.assert_allclose(back.points, mesh.vertices, atol=1e-5)
        assert np.array_equal(tri, mesh.faces)
    if suffix == ".ply":
        n = np.stack([back.point_data[k] for k in ("nx", "ny", "nz")], axis=1)
        np.testing.assert_allclose(n, mesh.normals, atol=1e-6)
    with pytest.raises(voxray.ParameterError, match="mesh file type '.vtk'"):
        mesh.save(tmp_path / "m.vtk")


def test_mesh_cli_prints_statistics(tmp_path):
    r = run_cli("mesh", "sample:ball", "--iso-level", "0.5", "-o", str(tmp_path / "b.ply"))
    assert r.returncode == 0, r.stderr
    assert "watertight, Euler characteristic 2, 1 component(s)" in r.stdout
    assert (tmp_path / "b.ply").stat().st_size > 1000
    r = run_cli("mesh", "sample:ball", "--iso-level", "nan", "-o", str(tmp_path / "c.ply"))
    assert r.returncode == 2 and "`iso_level`" in r.stderr
    assert not (tmp_path / "c.ply").exists()


def test_mesh_render_lines_up_with_the_ray_caster():
    from scipy.ndimage import binary_dilation, binary_erosion

    ball = voxray.phantoms.ball(48, 18.0)
    mesh = voxray.isosurface(ball, 0.5)
    for cam in (voxray.Camera(), voxray.Camera(azimuth=40, elevation=25, projection="perspective")):
        pic = voxray.render_mesh(mesh, camera=cam, volume=ball, size=80)
        mip = voxray.render(ball, "mip", camera=cam, size=80)
        covered, inside = pic.rgba[..., 3] > 0, mip.values > 0.5
        # Within one pixel: each silhouette lies between the other's erosion and dilation.
        assert np.all(binary_erosion(inside) <= covered) and np.all(covered <= binary_dilation(inside))
        assert pic.camera == mip.camera


def test_render_cli_mesh_level(tmp_path):
    from PIL import Image as PILImage

    r = run_cli("render", "sample:ball", "--mesh-level", "0.5", "--size", "48", "-o", str(tmp_path / "m.png"))
    assert r.returncode == 0, r.stderr
    assert "mesh at level 0.5" in r.stdout
    img = np.asarray(PILImage.open(tmp_path / "m.png"))
    assert img.shape == (48, 48, 3) and img[24, 24].max() > 100 and img[0, 0].max() == 0


def _stl_normals(path) -> np.ndarray:
    """The facet normals of a binary STL, read by hand (80-byte header, count, 50 bytes each)."""
    raw = open(path, "rb").read()
    n = int(np.frombuffer(raw[80:84], "<u4")[0])
    rec = np.frombuffer(raw[84:84 + 50 * n], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", 9), ("a", "<u2")]))
    return rec["n"]


def _levelled_ball(dtype) -> Volume:
    """Integer distances from the centre: many voxels hold exactly the level."""
    z, y, x = np.mgrid[:40, :40, :40]
    r = np.sqrt((x - 19.5) ** 2 + (y - 19.5) ** 2 + (z - 19.5) ** 2)
    return Volume(np.clip(np.round(15 - r), 0, 255).astype(dtype))


@pytest.mark.parametrize("dtype, level", [(np.uint8, 5), (np.int16, 3), (np.float32, 7)])
def test_voxels_at_the_level_give_no_zero_area_triangles(dtype, level):
    from skimage.measure import marching_cubes, mesh_surface_area

    vol = _levelled_ball(dtype)
    assert (vol.data == level).sum() > 500
    mesh = voxray.isosurface(vol, level)
    v, f = mesh.vertices, mesh.faces.astype(np.int64)
    area = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert area.min() > 0
    s = mesh.stats()
    assert s.watertight and s.euler_characteristic == 2 and s.components == 1
    # The surface itself is unchanged: scikit-image's (with its zero-area triangles) has its area.
    sv, sf, _, _ = marching_cubes(vol.data.astype(np.float32), level)
    assert s.area == pytest.approx(mesh_surface_area(sv, sf), rel=0.005)


def test_engine_stl_has_defined_normals_and_says_why_it_is_open(tmp_path, shared_data):
    from conftest import data_file

    engine = data_file(shared_data, "engine.nii.gz")
    r = run_cli("mesh", str(engine), "--iso-level", "100", "-o", str(tmp_path / "e.stl"))
    assert r.returncode == 0, r.stderr
    assert "open: " in r.stdout and "where the object meets the volume's box (--cap closes it there)" in r.stdout
    normals = _stl_normals(tmp_path / "e.stl")
    assert np.isfinite(normals).all() and np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-3)
    r = run_cli("mesh", str(engine), "--iso-level", "100", "--cap", "-o", str(tmp_path / "c.ply"))
    assert r.returncode == 0 and ", watertight," in r.stdout and "open:" not in r.stdout, r.stdout


def test_cap_closes_the_surface_on_the_box_faces():
    cube = Volume(np.ones((4, 5, 6), np.float32), spacing=(2, 1, 0.5), origin=(10, 20, 30))
    open_mesh = voxray.isosurface(cube, 0.5)
    assert open_mesh.stats().watertight  # all above the level and nothing to cross: no surface
    assert len(open_mesh.faces) == 0
    capped = voxray.isosurface(cube, 0.5, cap=True)
    s = capped.stats()
    assert s.watertight and s.components == 1 and s.euler_characteristic == 2
    # Every face of the box gets a flat cap half a voxel beyond the outer voxel centres.
    ijk = (np.c_[capped.vertices, np.ones(len(capped.vertices))] @ np.linalg.inv(cube.affine).T)[:, :3]
    for axis, n in enumerate(cube.dims):
        assert np.isclose(ijk[:, axis], -0.5).any() and np.isclose(ijk[:, axis], n - 0.5).any()
        assert ijk[:, axis].min() >= -0.5 - 1e-9 and ijk[:, axis].max() <= n - 0.5 + 1e-9
    # Flat caps: the box's volume less its bevelled edges and corners, nothing beyond it.
    assert 0.85 * 120 < s.volume < 120


def test_a_missing_voxel_is_cut_out_half_way_to_its_neighbours():
    """A NaN voxel counts as below the level: inside a solid block, the surface around it is
    the octahedron through the midpoints of its six edges (where the nearest voxel changes),
    with normals pointing at it, closed, and the same from the vector and the portable
    kernels; no vertex or normal is NaN."""
    from voxray import Execution

    data = np.zeros((9, 9, 9), np.float32)
    data[1:-1, 1:-1, 1:-1] = 1.0
    data[4, 4, 4] = np.nan
    meshes = {k: voxray.isosurface(Volume(data), 0.5, execution=Execution(kernels=k)) for k in ("auto", "portable")}
    for kernels, m in meshes.items():
        assert np.isfinite(m.vertices).all() and np.isfinite(m.normals).all(), kernels
        centre = np.array([4.0, 4.0, 4.0])
        near = np.linalg.norm(m.vertices - centre, axis=1) < 1.0
        assert near.sum() == 6, kernels
        offsets = m.vertices[near] - centre
        np.testing.assert_allclose(np.sort(np.abs(offsets).max(axis=1)), 0.5)
        np.testing.assert_allclose(np.abs(offsets).sum(axis=1), 0.5)  # on the axes
        np.testing.assert_allclose(m.normals[near], -offsets / 0.5, atol=1e-6)
        s = m.stats()
        assert s.watertight and s.consistently_oriented and s.components == 2, kernels
    for key in ("vertices", "normals", "faces"):
        np.testing.assert_array_equal(getattr(meshes["auto"], key), getattr(meshes["portable"], key))
