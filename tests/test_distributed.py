"""Bricked, out-of-core and distributed rendering: equal to the single-process render, on a
LocalCluster of two worker processes, with a worker killed mid-job, within bounded memory on
a 2 GiB zarr volume, and with Dask hidden."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import voxray
from voxray import Camera, TransferFunction, distributed

TF = TransferFunction([(0, 0, 0, 0, 0), (0.2, 0, 0, 0, 0), (0.5, 1, 0.6, 0.3, 0.3), (1, 1, 1, 1, 0.8)])


def blob(shape=(30, 26, 34)):
    z, y, x = np.mgrid[: shape[0], : shape[1], : shape[2]].astype(np.float32)
    r2 = (x - 15) ** 2 + (y - 12) ** 2 + (z - 14) ** 2
    return voxray.Volume(np.exp(-r2 / 60) + 0.2 * ((x * 7 + y * 3 + z * 5) % 11) / 11, spacing=(1.2, 1.0, 0.9))


CAMERAS = [Camera(azimuth=30, elevation=20), Camera(azimuth=-50, elevation=-35, projection="perspective", fov=40)]
BRICKS = [8, (1, 26, 34), (30, 26, 1), (11, 1, 34)]


@pytest.mark.parametrize("mode", ["xray", "mip", "minip", "average"])
def test_bricked_projections_equal_the_single_render_exactly(mode):
    vol = blob()
    for cam in CAMERAS:
        whole = voxray.render(vol, mode, camera=cam, size=40, depth=mode in ("mip", "minip"))
        for brick in BRICKS:
            got = distributed.render(vol, mode, camera=cam, size=40, brick=brick, depth=mode in ("mip", "minip"))
            if mode == "xray" or mode == "average":
                assert np.allclose(got.values, whole.values, rtol=1e-6, atol=1e-6), brick
            else:
                assert np.array_equal(got.values, whole.values), brick
                assert np.array_equal(got.depth, whole.depth, equal_nan=True), brick
            assert np.array_equal(got.hit, whole.hit)


@pytest.mark.parametrize("look", [dict(mode="dvr", transfer_function=TF), dict(mode="dvr", transfer_function=TF, shade=True),
                                  dict(mode="dvr", transfer_function=TF, preintegrate=True),
                                  dict(mode="iso", iso_level=0.6)])
def test_bricked_colour_equals_the_single_render(look):
    vol = blob()
    for cam in CAMERAS:
        whole = voxray.render(vol, camera=cam, size=40, early_stop=1.0, step=0.45, **look)
        for brick in BRICKS:
            got = distributed.render(vol, camera=cam, size=40, early_stop=1.0, step=0.45, brick=brick, **look)
            assert np.abs(got.values - whole.values).max() < 1e-5, (brick, look)


def test_a_ray_in_the_plane_of_a_brick_face_counts_once():
    """Head-on, 32 pixels over 64 voxels: rows of rays run exactly in the planes of the inner
    faces of 9-voxel bricks (index 8.5, 17.5, ...), parallel to them. Each such ray belongs
    to one brick, so line integrals and composites equal the single render's."""
    vol = voxray.load("sample:ball")
    for mode in ("xray", "average"):
        whole = voxray.render(vol, mode, size=32)
        got = distributed.render(vol, mode, size=32, brick=9)
        assert np.allclose(got.values, whole.values, rtol=1e-6, atol=1e-6), mode
    whole = voxray.render(vol, "dvr", transfer_function=TF, size=32, early_stop=1.0, step=0.5)
    got = distributed.render(vol, "dvr", transfer_function=TF, size=32, early_stop=1.0, step=0.5, brick=9)
    assert whole.values[..., 3].max() > 0.5 and np.abs(got.values - whole.values).max() < 1e-5


def test_progress_and_errors():
    seen = []
    distributed.render(blob(), "mip", size=16, brick=16, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(i, 12) for i in range(1, 13)]  # 2 x 2 x 3 bricks
    with pytest.raises(voxray.ParameterError, match="`brick`"):
        distributed.render(blob(), "mip", brick=0)
    with pytest.raises(voxray.ParameterError, match="`box`"):
        distributed.render(blob(), "dvr", box=True)
    with pytest.raises(voxray.ParameterError, match="`step`"):
        distributed.render(blob(), "dvr", step=2.0, brick=8)


@pytest.fixture(scope="module")
def cluster():
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(c)
    yield client
    client.close()
    c.close()


def test_on_a_local_cluster_of_two_worker_processes(cluster):
    vol = blob()
    assert len(cluster.scheduler_info()["workers"]) == 2
    for cam in CAMERAS:
        for brick in [(10, 9, 12)] + BRICKS[1:]:
            for mode in ("mip", "xray"):
                whole = voxray.render(vol, mode, camera=cam, size=40)
                got = distributed.render(vol, mode, camera=cam, size=40, brick=brick, client=cluster)
                if mode == "mip":
                    assert np.array_equal(got.values, whole.values), brick
                else:
                    assert np.allclose(got.values, whole.values, rtol=1e-6, atol=1e-6), brick
            for look in (dict(mode="dvr", transfer_function=TF, shade=True), dict(mode="iso", iso_level=0.6)):
                whole = voxray.render(vol, camera=cam, size=40, early_stop=1.0, step=0.45, **look)
                got = distributed.render(vol, camera=cam, size=40, early_stop=1.0, step=0.45, brick=brick,
                                         client=cluster, **look)
                assert np.abs(got.values - whole.values).max() < 1e-5, (brick, look)


def test_distributed_meshes_weld_into_the_single_machine_mesh(cluster):
    ball = voxray.phantoms.ball(40, 14.0)
    whole = voxray.isosurface(ball, 0.5)
    for client, brick in ((None, 7), (None, (1, 40, 3)), (cluster, (13, 11, 9))):
        mesh = distributed.isosurface(ball, 0.5, client=client, brick=brick)
        st, sw = mesh.stats(), whole.stats()
        assert st.watertight and st.components == 1 and st.euler_characteristic == 2
        assert len(mesh.vertices) == len(whole.vertices) and len(mesh.faces) == len(whole.faces)
        assert abs(st.area - sw.area) < 1e-9 * sw.area
        key = lambda v: np.unique(np.round(v, 9), axis=0)  # noqa: E731
        assert np.array_equal(key(mesh.vertices), key(whole.vertices))


def test_mesh_from_the_cli_brick_by_brick(tmp_path):
    from test_errors import run_cli

    r = run_cli("mesh", "sample:ball", "--iso-level", "0.5", "--bricked", "--brick", "20", "-o", str(tmp_path / "b.ply"))
    assert r.returncode == 0, r.stderr
    r2 = run_cli("mesh", "sample:ball", "--iso-level", "0.5", "-o", str(tmp_path / "w.ply"))
    line = lambda out: [x for x in out.splitlines() if "area" in x]  # noqa: E731
    assert line(r.stdout) == line(r2.stdout)


def test_a_worker_killed_mid_job_is_replaced_and_the_result_is_right(cluster):
    vol = blob((40, 40, 40))
    whole = voxray.render(vol, "mip", size=48)
    killed = []
    pids = cluster.run(os.getpid)  # worker address -> process id

    def kill_one(done, total):
        if done == 3 and not killed:
            victim = sorted(pids)[0]
            killed.append(victim)
            os.kill(pids[victim], signal.SIGKILL)

    got = distributed.render(vol, "mip", size=48, brick=5, client=cluster, progress=kill_one)
    assert killed
    assert np.array_equal(got.values, whole.values)
    cluster.wait_for_workers(2, timeout=60)


def test_without_dask_the_flag_says_what_to_install(tmp_path):
    hide = textwrap.dedent("""
        import sys
        sys.modules["distributed"] = None   # importing it now raises ImportError
        sys.modules["dask"] = None
        from voxray.cli import main
        sys.exit(main(sys.argv[1:]))
    """)
    run = lambda *a: subprocess.run([sys.executable, "-c", hide, *a], capture_output=True, text=True)  # noqa: E731
    r = run("render", "sample:ball", "--dask", "local:2", "-o", str(tmp_path / "a.png"))
    assert r.returncode != 0 and r.stderr.strip() == (
        "voxray: error: invalid parameter `dask`: Dask is not installed: pip install 'voxray[dask]' (dask and distributed)")
    r = run("render", "sample:ball", "--bricked", "--brick", "16", "-o", str(tmp_path / "b.png"))
    assert r.returncode == 0, r.stderr
    r = run("render", "sample:ball", "-o", str(tmp_path / "c.png"))
    assert r.returncode == 0, r.stderr


BIG = textwrap.dedent("""
    import sys, numpy as np, zarr
    n, c = int(sys.argv[2]), 256
    arr = zarr.open_array(sys.argv[1], mode="w", shape=(n, n, n), chunks=(c, c, c), dtype="uint8", zarr_format=2)
    # A ball of 200 (radius 0.15 n) in low-valued noise; integer maths only.
    R2 = int((0.15 * n) ** 2)
    for z in range(0, n, c):
        zz = np.arange(z, min(z + c, n), dtype=np.int64)[:, None, None] - n // 2
        for y in range(0, n, c):
            yy = np.arange(y, min(y + c, n), dtype=np.int64)[None, :, None] - n // 2
            for x in range(0, n, c):
                xx = np.arange(x, min(x + c, n), dtype=np.int64)[None, None, :] - n // 2
                inside = (xx * xx + yy * yy + zz * zz) < R2
                arr[z:z + c, y:y + c, x:x + c] = (inside * 200 + ((xx - yy + zz) & 31)).astype(np.uint8)
""")

RENDER = textwrap.dedent("""
    import resource, sys, numpy as np, voxray
    from voxray import distributed
    vol = voxray.load(sys.argv[1], max_voxels=2**33)
    assert not vol.is_loaded
    kw = dict(size=64, brick=256)
    mip = distributed.render(vol, "mip", step=2.0, **kw)
    tf = voxray.TransferFunction([(0, 0, 0, 0, 0), (150, 0, 0, 0, 0), (200, 1, 0.8, 0.6, 0.5), (255, 1, 1, 1, 0.5)])
    dvr = distributed.render(vol, "dvr", step=1.0, transfer_function=tf, **kw)
    mesh = distributed.isosurface(vol, 100, brick=256)
    assert not vol.is_loaded
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    st = mesh.stats()
    r = 0.15 * int(sys.argv[2])
    print(peak, float(mip.values.max()), float(dvr.values[..., 3].max()), st.watertight, st.area / (4 * np.pi * r * r))
""")


def test_a_2_gib_zarr_renders_with_the_client_under_1_gib(tmp_path):
    n = 1292  # n^3 bytes > 2 GiB
    path = tmp_path / "big.zarr"
    w = subprocess.run([sys.executable, "-c", BIG, str(path), str(n)], capture_output=True, text=True)
    assert w.returncode == 0, w.stderr
    r = subprocess.run([sys.executable, "-c", RENDER, str(path), str(n)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    peak, mip_max, dvr_alpha, watertight, area_ratio = r.stdout.split()
    assert n**3 > 2 * 2**30
    assert float(peak) < 2**30, f"peak resident memory {float(peak) / 2**20:.0f} MiB"
    assert float(mip_max) >= 200 and float(dvr_alpha) > 0.5
    # The ball's surface, whole and closed; a voxelised ball's staircase adds about 8 % of area.
    assert watertight == "True" and 0.98 < float(area_ratio) < 1.15, area_ratio


def _layer_scene():
    """A CT-like base, a tilted map on its own coarser grid that reaches past the base's box,
    and opaque labelled balls drawn as surfaces: every way layers meet a brick's faces."""
    from voxray.labels import default_label_table
    from voxray.layers import Layer

    base = blob()
    z, y, x = np.mgrid[:20, :18, :22].astype(np.float32)
    tilt = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    stat = voxray.Volume(np.sin(x / 3) * np.cos(y / 4) * 6 + z / 5, spacing=(1.3, 1.6, 1.4), origin=(6.0, -4.0, 3.0),
                         direction=tilt)
    lz, ly, lx = np.mgrid[:30, :26, :34]
    lab = np.zeros((30, 26, 34), np.uint8)
    lab[(lx - 10) ** 2 + (ly - 13) ** 2 + (lz - 15) ** 2 <= 36] = 1
    lab[8:20, 5:14, 20:30] = 2
    table = default_label_table([0, 1, 2])
    grey = TransferFunction([(0, 0, 0, 0, 0), (0.3, 0, 0, 0, 0), (1.2, 1, 1, 1, 0.15)])
    return [Layer(base, transfer_function=grey), Layer(stat, colormap="hot", threshold=2.0, window=(-8.0, 8.0)),
            Layer(voxray.Volume(lab, spacing=base.spacing), labels=table, surface=True)]


LAYER_BRICKS = [9, (30, 7, 34), (11, 26, 5)]


@pytest.mark.parametrize("blend", ["over", "additive", "max"])
def test_bricked_layers_equal_the_single_layered_render(blend):
    """Brick by brick (every layer cut on the base's world bricks, blocks read on each layer's
    own grid at the positions the whole render reads), a layered render equals the single
    render with rays that do not stop early: max exactly, over and additive within the rounding
    of compositing the bricks' images."""
    from voxray.layers import render_layers

    layers = _layer_scene() if blend == "over" else _layer_scene()[:2]
    for cam in CAMERAS:
        whole = render_layers(layers, cam, blend=blend, size=40, early_stop=1.0, background=None)
        assert whole.values[..., 3].max() > 0.3
        for brick in LAYER_BRICKS:
            got = distributed.render_layers(layers, cam, blend=blend, size=40, early_stop=1.0, background=None,
                                            brick=brick)
            if blend == "max":
                assert np.array_equal(got.values, whole.values), brick
                assert np.array_equal(got.depth, whole.depth, equal_nan=True), brick
            else:
                assert np.abs(got.values - whole.values).max() < 1e-5, (brick, blend)
            assert np.array_equal(got.hit, whole.hit)


def test_bricked_colour_volume_and_lazy_layers(tmp_path):
    """A colour volume (three component layers) brick by brick equals its single render; a
    layer opened lazily from zarr is read block by block and stays unloaded."""
    zarr = pytest.importorskip("zarr")
    from voxray.layers import Layer, color_layers, render_layers

    z, y, x = np.mgrid[:24, :20, :28]
    comps = [voxray.Volume(((a * 9) % 256).astype(np.uint8)) for a in (x, y, z)]
    layers = color_layers(comps, opacity=0.3)
    whole = render_layers(layers, blend="color", size=32, early_stop=1.0, background=None)
    got = distributed.render_layers(layers, blend="color", size=32, early_stop=1.0, background=None, brick=7)
    assert whole.values[..., 3].max() > 0.3
    assert np.abs(got.values - whole.values).max() < 1e-5

    base = blob()
    zarr.save_array(str(tmp_path / "base.zarr"), base.data, zarr_format=2)
    lazy = voxray.load(tmp_path / "base.zarr")
    assert not lazy.is_loaded
    tf = TransferFunction([(0, 0, 0, 0, 0), (0.3, 0, 0, 0, 0), (1.2, 1, 1, 1, 0.15)])
    want = render_layers([Layer(voxray.Volume(base.data), transfer_function=tf), Layer(comps[0], colormap="green",
                                                                                         window=(0, 255))],
                         size=32, early_stop=1.0, background=None, blend="additive")
    seen = []
    got = distributed.render_layers([Layer(lazy, transfer_function=tf), Layer(comps[0], colormap="green",
                                                                               window=(0, 255))],
                                    size=32, early_stop=1.0, background=None, blend="additive", brick=12,
                                    progress=lambda d, t: seen.append((d, t)))
    assert not lazy.is_loaded
    assert np.abs(got.values - want.values).max() < 1e-5
    assert seen[-1][0] == seen[-1][1] == len(seen) > 2


def test_bricked_layers_on_a_local_cluster(cluster, tmp_path):
    """On two worker processes, in-memory layers and a lazy zarr layer (each task reads its
    own block of it) give the single render."""
    zarr = pytest.importorskip("zarr")
    from voxray.layers import Layer, render_layers

    layers = _layer_scene()
    zarr.save_array(str(tmp_path / "base.zarr"), layers[0].volume.data, zarr_format=2)
    lazy = voxray.load(tmp_path / "base.zarr")
    assert not lazy.is_loaded
    mixed = [Layer(lazy, transfer_function=layers[0].transfer_function), layers[1]]
    cam = CAMERAS[0]
    for blend, ls in (("additive", mixed), ("over", layers), ("max", layers[:2])):
        kw = dict(blend=blend, size=40, early_stop=1.0, background=None)
        got = distributed.render_layers(ls, cam, brick=(10, 9, 12), client=cluster, **kw)
        if ls is mixed:
            assert not lazy.is_loaded  # read block by block on the workers
        whole = render_layers(ls, cam, **kw)
        assert whole.values[..., 3].max() > 0.3
        assert np.abs(got.values - whole.values).max() < 1e-5, blend


def test_bricked_layers_say_what_is_wrong():
    from voxray.layers import Layer

    ball = voxray.phantoms.ball(16)
    far = voxray.Volume(ball.data, origin=(500.0, 0.0, 0.0))
    with pytest.raises(voxray.ParameterError, match="layer 1 does not overlap"):
        distributed.render_layers([Layer(ball), Layer(far)], brick=8, size=16)
    with pytest.raises(voxray.ParameterError, match="`cancel`"):
        distributed.render_layers([Layer(ball)], brick=8, size=16, cancel=object())
    with pytest.raises(voxray.ParameterError, match="`brick`"):
        distributed.render_layers([Layer(ball)], brick=0, size=16)
