"""Label maps: colour tables in three formats, per-label statistics against SciPy, per-label
surfaces (watertight, neighbours sharing their boundary vertices, the area scikit-image finds)."""

from __future__ import annotations

import meshio
import numpy as np
import pytest

import voxray
from voxray.labels import label_meshes, label_stats, read_label_table

from conftest import data_file
from test_errors import run_cli


def test_niivue_and_itksnap_tables_of_the_atlas_agree(shared_data):
    nv = read_label_table(data_file(shared_data, "AllenAtlas.json"))
    it = read_label_table(data_file(shared_data, "AllenAtlas_itksnap.txt"))
    common = sorted(set(nv.labels) & set(it.labels) - {0})
    assert len(common) > 100
    for v in common:
        assert nv[v].color == it[v].color, v
        assert nv[v].name.split()[0] == it[v].name.split()[0], v  # "OB" and "OB - 10307"
    assert not nv[0].visible


def test_freesurfer_lut_and_bad_tables(tmp_path):
    p = tmp_path / "FreeSurferColorLUT.txt"
    p.write_text("#No. Label Name:                R   G   B   A\n\n0   Unknown                    0   0   0   0\n"
                 "2   Left-Cerebral-White-Matter 245 245 245 0\n17  Left-Hippocampus           220 216  20 0\n")
    t = read_label_table(p)
    assert t[17].name == "Left-Hippocampus" and t[17].color == (220 / 255, 216 / 255, 20 / 255)
    assert t[17].opacity == 1.0 and t[2].visible and not t[0].visible
    for text, problem in (("1 2 3\n", "line 1"), ('{"R": [1, 2]}', "arrays R, G, B"), ("", "no labels")):
        bad = tmp_path / "bad.txt"
        bad.write_text(text)
        with pytest.raises(voxray.ReadError, match=problem):
            read_label_table(bad)


def test_label_statistics_against_scipy(shared_data):
    from scipy import ndimage

    atlas = voxray.load(data_file(shared_data, "AllenAtlas.nii.gz"))
    stats = label_stats(atlas)
    data = atlas.data
    values = [s["label"] for s in stats]
    assert values == [int(v) for v in np.unique(data) if v != 0]
    coms = ndimage.center_of_mass(np.ones_like(data, np.float32), data, values[:20])
    boxes = ndimage.find_objects(data)
    vv = 0.5 ** 3
    for s, com in zip(stats[:20], coms):
        assert s["voxels"] == int((data == s["label"]).sum())
        assert s["volume"] == pytest.approx(s["voxels"] * vv)
        np.testing.assert_allclose(s["centroid"], atlas.index_to_world(np.asarray(com)[::-1]), atol=1e-6)
        sl = boxes[s["label"] - 1]
        assert s["bbox"] == tuple(x for q in sl for x in (q.start, q.stop - 1))


def _interface_points(data, a, b, affine) -> set:
    """World midpoints of the voxel edges between a label-``a`` and a label-``b`` voxel."""
    pts = []
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        d0, d1 = data[tuple(lo)], data[tuple(hi)]
        k = np.argwhere(((d0 == a) & (d1 == b)) | ((d0 == b) & (d1 == a))).astype(np.float64)
        k[:, axis] += 0.5
        ijk = k[:, ::-1]
        pts.append(ijk @ affine[:3, :3].T + affine[:3, 3])
    return {tuple(p) for p in np.concatenate(pts)}


def test_neighbouring_labels_share_their_boundary_vertices_exactly(shared_data):
    from skimage.measure import marching_cubes, mesh_surface_area

    atlas = voxray.load(data_file(shared_data, "AllenAtlas.nii.gz"))
    data = atlas.data
    # Two labels that touch, and a third.
    pairs = {}
    for axis in range(3):
        a = np.moveaxis(data, axis, 0)
        d0, d1 = a[:-1].ravel(), a[1:].ravel()
        touch = (d0 != d1) & (d0 > 0) & (d1 > 0)
        for x, y in zip(d0[touch][:20000], d1[touch][:20000]):
            key = (min(x, y), max(x, y))
            pairs[key] = pairs.get(key, 0) + 1
    (a, b), _ = max(pairs.items(), key=lambda kv: kv[1])
    meshes = label_meshes(atlas, [int(a), int(b)])
    va = {tuple(v) for v in meshes[a].vertices}
    vb = {tuple(v) for v in meshes[b].vertices}
    shared = _interface_points(data, a, b, atlas.affine)
    assert len(shared) > 100
    assert shared <= va and shared <= vb  # the same floats in both surfaces
    for v, m in meshes.items():
        s = m.stats()
        assert s.watertight and s.consistently_oriented, v
        # scikit-image's marching cubes of the same indicator (padded): the same area.
        ind = np.pad((data == v).astype(np.float32), 1)
        sv, sf, _, _ = marching_cubes(ind, 0.5, spacing=atlas.spacing)
        # (Binary indicators are full of ambiguous faces, which Lewiner's cases and our
        # asymptotic decider resolve differently: areas agree to a few per cent.)
        assert s.area == pytest.approx(mesh_surface_area(sv, sf), rel=0.03), v
        assert s.volume == pytest.approx(int((data == v).sum()) * 0.125, rel=0.1), v


def test_mesh_labels_cli_writes_one_file_or_one_per_label(tmp_path):
    from voxray.io import save

    seg = np.zeros((10, 12, 14), np.uint8)
    seg[2:8, 2:10, 2:7] = 1
    seg[2:8, 2:10, 7:12] = 2
    seg[0:3, 0:3, 0:3] = 5  # touches the volume's box: still closed
    save(voxray.Volume(seg, spacing=(2, 1, 1)), tmp_path / "seg.nii.gz")
    r = run_cli("mesh", str(tmp_path / "seg.nii.gz"), "--labels", "-o", str(tmp_path / "all.ply"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("watertight") == 3
    plyfile = pytest.importorskip("plyfile")
    ply = plyfile.PlyData.read(str(tmp_path / "all.ply"), mmap=False)
    assert sorted(set(ply["vertex"]["label"].tolist())) == [1, 2, 5]
    m = meshio.read(tmp_path / "all.ply")  # and an ordinary PLY reader reads it
    assert len(m.points) == len(ply["vertex"]["x"]) and sorted(set(m.point_data["label"].tolist())) == [1, 2, 5]
    r = run_cli("mesh", str(tmp_path / "seg.nii.gz"), "--labels", "--only", "2,5", "-o", str(tmp_path / "each"))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "each").iterdir()) == ["label_2.ply", "label_5.ply"]
    r = run_cli("mesh", str(tmp_path / "seg.nii.gz"), "--labels", "--only", "9", "-o", str(tmp_path / "x.ply"))
    assert r.returncode == 2 and "`labels`" in r.stderr
    r = run_cli("info", str(tmp_path / "seg.nii.gz"), "--labels")
    assert r.returncode == 0 and "3 labels" in r.stdout


@pytest.mark.parametrize("table_file", ["AllenAtlas.json", "AllenAtlas_itksnap.txt"])
def test_a_label_map_renders_each_structure_in_its_table_colour_where_it_is_frontmost(shared_data, table_file,
                                                                                     tmp_path):
    """Looking along +z with one pixel per voxel, each pixel shows the colour the table gives
    the first labelled voxel of its column (numpy finds it), from either colour table file."""
    atlas_path = data_file(shared_data, "AllenAtlas.nii.gz")
    table_path = data_file(shared_data, table_file)
    atlas = voxray.load(atlas_path)
    table = read_label_table(table_path)
    nz, ny, nx = atlas.shape
    out = tmp_path / "labels.npy"
    r = run_cli("render", str(atlas_path), "--mode", "dvr", "--label-table", str(table_path),
                "--size", f"{nx}x{ny}", "-o", str(out))
    assert r.returncode == 0, r.stderr
    rgba = np.load(out)
    data = atlas.data
    hit = (data > 0).any(axis=0)
    first = np.argmax(data > 0, axis=0)
    front = np.take_along_axis(data, first[None], axis=0)[0]
    want = np.zeros((ny, nx, 3))
    for v in np.unique(front[hit]):
        want[(front == v) & hit] = table[int(v)].color if int(v) in table else (np.nan, np.nan, np.nan)
    known = hit & np.isfinite(want[..., 0])
    assert known.sum() > 0.3 * hit.sum()
    np.testing.assert_allclose(rgba[known][:, :3], want[known], atol=1e-5)
    assert (rgba[~hit][:, 3] == 0).all()  # no label: clear


def test_a_nifti_of_intent_label_renders_as_labels_by_default(shared_data, tmp_path):
    atlas_path = data_file(shared_data, "AllenAtlas.nii.gz")
    assert voxray.load(atlas_path).intent == "label"  # the header says so
    a, b = tmp_path / "a.npy", tmp_path / "b.npy"
    for out, extra in ((a, []), (b, ["--label-table", "default"])):
        r = run_cli("render", str(atlas_path), "--mode", "dvr", "--size", "64", "-o", str(out), *extra)
        assert r.returncode == 0, r.stderr
    np.testing.assert_array_equal(np.load(a), np.load(b))
    assert voxray.load("sample:ball").intent is None
