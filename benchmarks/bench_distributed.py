"""Bricked rendering and meshing of synthetic zarr volumes (1024^3 and 2048^3 uint8):
one process against a LocalCluster of two worker processes, with peak memory and how the
time divides between reading, rendering bricks and compositing, and a model of the scaling to
N machines checked against the measured points.

Each measurement runs in a fresh process (peak memory is that process's ru_maxrss; with the
cluster, the client's). Images 512 x 512, bricks of 256^3, MIP at step 1 voxel, DVR at step 1
voxel with a two-material transfer function, isosurface at level 100 (1024^3 only: the 2048^3
sphere has ~20 million triangles).

Run: python benchmarks/bench_distributed.py [--sizes 1024,2048] [--work /tmp] [--out BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import DEFAULT_OUT, write_section  # noqa: E402

WRITE = textwrap.dedent("""
    import sys, numpy as np, zarr
    n, c = int(sys.argv[2]), 256
    arr = zarr.open_array(sys.argv[1], mode="w", shape=(n, n, n), chunks=(c, c, c), dtype="uint8", zarr_format=2)
    R2 = int((0.45 * n) ** 2)
    for z in range(0, n, c):
        zz = np.arange(z, min(z + c, n), dtype=np.int64)[:, None, None] - n // 2
        for y in range(0, n, c):
            yy = np.arange(y, min(y + c, n), dtype=np.int64)[None, :, None] - n // 2
            for x in range(0, n, c):
                xx = np.arange(x, min(x + c, n), dtype=np.int64)[None, None, :] - n // 2
                inside = (xx * xx + yy * yy + zz * zz) < R2
                shells = ((xx + yy + zz) & 127) < 16
                # Inside 150..241 (never below the iso level 100), outside 0..31: one surface.
                arr[z:z + c, y:y + c, x:x + c] = (inside * (150 + 60 * shells) + ((xx - yy) & 31)).astype(np.uint8)
""")

RUN = textwrap.dedent("""
    import json, resource, sys, time, voxray
    from voxray import distributed
    path, what, workers = sys.argv[1], sys.argv[2], int(sys.argv[3])
    vol = voxray.load(path, max_voxels=2**36)
    client = None
    if workers:
        from distributed import Client, LocalCluster
        client = Client(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None))
    tf = voxray.TransferFunction([(0, 0, 0, 0, 0), (140, 0, 0, 0, 0), (160, 0.9, 0.6, 0.4, 0.05),
                                  (220, 1, 1, 1, 0.6), (255, 1, 1, 1, 0.6)])
    t = time.perf_counter()
    timing = None
    if what == "mesh":
        mesh = distributed.isosurface(vol, 100, client=client, brick=256)
        extra = len(mesh.faces)
    else:
        kw = dict(transfer_function=tf) if what == "dvr" else {}
        img = distributed.render(vol, what, client=client, brick=256, size=512, step=1.0,
                                 camera=voxray.Camera(azimuth=30, elevation=20), **kw)
        extra, timing = 0, img.timing
    wall = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"wall": wall, "peak": peak, "timing": timing, "faces": extra}))
""")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1024,2048")
    ap.add_argument("--work", default=tempfile.gettempdir())
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    args = ap.parse_args(argv)
    rows, points = [], []
    for n in (int(v) for v in args.sizes.split(",")):
        path = Path(args.work) / f"voxray-bench-{n}.zarr"
        shutil.rmtree(path, ignore_errors=True)
        subprocess.run([sys.executable, "-c", WRITE, str(path), str(n)], check=True)
        bricks = math.ceil(n / 256) ** 3
        try:
            for what in ("mip", "dvr", "mesh"):
                if what == "mesh" and n > 1024:
                    continue
                for workers in (0, 2):
                    r = subprocess.run([sys.executable, "-c", RUN, str(path), what, str(workers)],
                                       capture_output=True, text=True)
                    if r.returncode != 0:
                        raise SystemExit(f"bench: {what} on {n}^3 failed: {r.stderr.strip().splitlines()[-1]}")
                    m = json.loads(r.stdout.strip().splitlines()[-1])
                    rows.append((n, what, workers, m, bricks))
                    if m["timing"]:
                        points.append((n, what, workers, m, bricks))
        finally:
            shutil.rmtree(path, ignore_errors=True)
    lines = ["## Bricked and distributed rendering", "",
             "Produced by `python benchmarks/bench_distributed.py` (see its docstring for the setup).", "",
             "| volume | job | where | wall (s) | peak memory (MiB) | read (s) | render (s) | composite (s) | triangles |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for n, what, workers, m, _ in rows:
        t = m["timing"] or {}
        where = "one process" if not workers else f"LocalCluster, {workers} workers (client memory)"
        cells = [f"{t[k]:.1f}" if k in t else "-" for k in ("read", "render", "composite")]
        faces = f"{m['faces']}" if what == "mesh" else "-"
        lines.append(f"| {n}^3 | {what} | {where} | {m['wall']:.1f} | {m['peak'] / 2**20:.0f} | " + " | ".join(cells)
                     + f" | {faces} |")
    # Model of N machines of this one's kind: the bricks' reading and rendering divide among
    # them; the reduction tree moves and composites partial images, of which only its log2(bricks)
    # levels run one after another.
    lines += ["", "Read, render and composite are seconds summed over bricks (on two workers the tasks overlap and "
              "contend for the same two cores, so the sums exceed the wall time).", "",
              "Model for N machines like this one: `T(N) = max(read, render) / N + log2(bricks) * (c * pixels + "
              "partial bytes / bandwidth)` (reading the next brick overlaps rendering this one, so the slower of "
              "the two sets the pace), with `c` the compositing cost per pixel fitted on the one-process run "
              "(`bricks - 1` composites) and a partial image of 512 x 512 pixels at 12 bytes (projections) or 20 "
              "bytes (RGBA + depth) moving at 1 GB/s between machines.", "",
              "| volume | job | bricks | c (ns/pixel) | T(1) model (s) | T(1) measured (s) | T(2) model (s) | T(8) model (s) | "
              "2 workers on this one machine, measured (s) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for n, what, workers, m, bricks in points:
        if workers:
            continue
        t = m["timing"]
        px = 512 * 512
        c = t["composite"] / max(bricks - 1, 1) / px
        move = px * (12 if what != "dvr" else 20) / 1e9

        def model(machines):
            depth = math.log2(max(bricks, 2)) if machines > 1 else (bricks - 1)
            return max(t["read"], t["render"]) / machines + depth * (c * px + (move if machines > 1 else 0))

        meas = next((p[3]["wall"] for p in points if p[0] == n and p[1] == what and p[2] == 2), float("nan"))
        lines.append(f"| {n}^3 | {what} | {bricks} | {c * 1e9:.2f} | {model(1):.1f} | {m['wall']:.1f} | "
                     f"{model(2):.1f} | {model(8):.1f} | {meas:.1f} |")
    lines += ["", "The model's T(1) is checked against the one-process measurement in the table. Two workers on this "
              "one 2-core machine are not two machines: they share the two cores that one process already keeps "
              "busy (rendering on both while reading ahead), and every partial image (about 3 MB here) crosses a "
              "process boundary through the scheduler; the last column shows what that costs. The model's compute "
              "term is the part that divides among machines; compositing stays a few percent of the total up to "
              "thousands of bricks at this image size."]
    text = "\n".join(lines) + "\n"
    write_section(Path(args.out), "bench_distributed", text)
    print(text)


if __name__ == "__main__":
    main()
