"""voxray's marching cubes against VTK (Flying Edges, marching cubes) and scikit-image, and
its oblique slices against scipy.ndimage.map_coordinates, on the real volumes.

Same data, same level, normals on for every contender. Times are medians of rounds in which
every contender runs once, in an order shuffled each round. The thread counts apply to voxray and to VTK's SMP tools.

The machines here are shared, and their speed drifts over minutes, not only from round to
round: one run can catch voxray in a slow minute and scikit-image in a quiet one. ``--runs N``
repeats the whole measurement N times, one after another, and reports per volume the median
over the runs of each time and of each run's ratios, with the ratios' range.

Run: python benchmarks/bench_geometry.py [--runs 9] [--data ../shared/data] [--out BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import voxray  # noqa: E402
from common import rounds, write_section  # noqa: E402

# The machines here are shared: a contender's time moves by a third from run to run, so the
# median is taken over enough rounds that one slow round cannot move it.
ROUNDS = 11
CASES = [("engine.nii.gz", 100.0), ("bonsai.nii.gz", None), ("heptane.nii.gz", None)]


def vtk_image(vol):
    import vtk
    from vtk.util import numpy_support

    img = vtk.vtkImageData()
    img.SetDimensions(*vol.dims)
    img.SetSpacing(*vol.spacing_xyz)
    img.GetPointData().SetScalars(numpy_support.numpy_to_vtk(vol.data.ravel(), deep=True))
    return img


def vtk_filter(kind, img, level):
    import vtk

    f = vtk.vtkFlyingEdges3D() if kind == "fe" else vtk.vtkMarchingCubes()
    f.SetInputData(img)
    f.SetValue(0, level)
    f.ComputeNormalsOn()

    def run():
        f.Modified()
        f.Update()
        return f.GetOutput().GetNumberOfPolys()

    return run


def schedules(times: list[float], workers: int = 2) -> dict:
    """The share of worker time spent waiting for the slowest, for slabs of measured cost
    ``times`` (in slab order) split among ``workers``: contiguous static blocks, interleaved
    slabs, and dynamic scheduling (each slab, in order, to the first worker that is free: what
    rayon's work stealing approximates)."""
    n, total = len(times), sum(times)
    block = -(-n // workers)
    static = [sum(times[w * block:(w + 1) * block]) for w in range(workers)]
    interleaved = [sum(times[w::workers]) for w in range(workers)]
    dynamic = [0.0] * workers
    for t in times:
        dynamic[dynamic.index(min(dynamic))] += t
    return {name: 1 - total / (workers * max(loads))
            for name, loads in (("static", static), ("interleaved", interleaved), ("dynamic", dynamic))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "BENCHMARKS.md"))
    ap.add_argument("--runs", type=int, default=1, help="whole measurements to take the median over")
    args = ap.parse_args(argv)
    if args.runs < 1:
        sys.exit("bench: --runs must be at least 1")
    import vtk
    from scipy.ndimage import map_coordinates
    from skimage.measure import marching_cubes

    smp = vtk.vtkSMPTools()
    runs = (f" in each of {args.runs} runs; the table gives the medians over the runs, of the times and of "
            "each run's ratios, with the lowest and highest run's ratio in parentheses") if args.runs > 1 else ""
    lines = ["", "## Isosurfaces", "",
             f"Produced by `python benchmarks/bench_geometry.py{f' --runs {args.runs}' if args.runs > 1 else ''}`. "
             f"Median of {ROUNDS} rounds{runs}, each round running every contender once in a shuffled "
             "order; triangles as each contender counts them.", "",
             "| volume | level | voxray 1 thr (ms) | voxray 2 thr (ms) | Flying Edges 2 thr (ms) | vtkMarchingCubes (ms) "
             "| skimage (ms) | FE / voxray | skimage / voxray | voxray triangles | FE triangles |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    cases = []
    for name, level in CASES:
        path = Path(args.data) / name
        if not path.exists():
            sys.exit(f"bench: {path} is absent")
        vol = voxray.load(path)
        if level is None:
            lo, hi = vol.value_range()
            level = 0.5 * (lo + hi)
        cases.append((name, level, vol, vtk_image(vol)))
    smp.Initialize(2)
    # Per volume, per run: the contenders' median times.
    per_run = {name: [] for name, *_ in cases}
    counts = {}
    for run in range(args.runs):
        for name, level, vol, img in cases:
            c = {
                "v1": lambda: voxray.isosurface(vol, level, threads=1),
                "v2": lambda: voxray.isosurface(vol, level, threads=2),
                "fe": vtk_filter("fe", img, level),
                "mc": vtk_filter("mc", img, level),
                "sk": lambda: marching_cubes(vol.data, level, spacing=vol.spacing),
            }
            per_run[name].append(rounds(c, ROUNDS))
            counts[name] = (len(voxray.isosurface(vol, level).faces), c["fe"]())
        if args.runs > 1:
            print(f"run {run + 1} of {args.runs} done", file=sys.stderr)
    ratios = []
    med = statistics.median
    for name, level, *_ in cases:
        ts = per_run[name]
        t = {k: med(r[k] for r in ts) for k in ts[0]}
        each = [(r["fe"] / r["v2"], r["sk"] / r["v2"], r["v1"] / r["v2"]) for r in ts]
        r = tuple(med(e[i] for e in each) for i in range(3))
        spread = tuple((min(e[i] for e in each), max(e[i] for e in each)) for i in range(3))
        ratios.append((r, spread))
        rng = (lambda i, f: f" ({spread[i][0]:{f}}-{spread[i][1]:{f}})") if args.runs > 1 else (lambda i, f: "")
        ntri, nfe = counts[name]
        lines.append(f"| {name} | {level:g} | {t['v1'] * 1e3:.0f} | {t['v2'] * 1e3:.0f} | {t['fe'] * 1e3:.0f} | "
                     f"{t['mc'] * 1e3:.0f} | {t['sk'] * 1e3:.0f} | {r[0]:.2f}x{rng(0, '.2f')} | "
                     f"{r[1]:.1f}x{rng(1, '.1f')} | {ntri} | {nfe} |")
    # Oblique slices.
    vol = voxray.load(Path(args.data) / "engine.nii.gz")
    normal = np.array([0.3, -0.5, 0.81])
    data64 = vol.data.astype(np.float32)
    sl = voxray.slice(vol, point=vol.center, normal=normal, pixel_size=0.5, size=512)
    h, w = sl.values.shape
    cols = (np.arange(w) + 0.5 - w / 2) * sl.pixel_size[0]
    rows = (np.arange(h) + 0.5 - h / 2) * sl.pixel_size[1]
    pts = sl.centre + cols[None, :, None] * sl.right - rows[:, None, None] * sl.up
    inv = np.linalg.inv(vol.affine)
    ijk = pts @ inv[:3, :3].T + inv[:3, 3]
    coords = [ijk[..., 2], ijk[..., 1], ijk[..., 0]]
    t = rounds({
        "v1": lambda: voxray.slice(vol, point=vol.center, normal=normal, pixel_size=0.5, size=512),
        "mc": lambda: map_coordinates(data64, coords, order=1, mode="nearest"),
    }, ROUNDS)
    fe = min(r[0] for r, _ in ratios)
    sk = min(r[1] for r, _ in ratios)
    sc = min(r[2] for r, _ in ratios)
    verdict = lambda ok: "met" if ok else "not met"  # noqa: E731
    scaling = ", ".join(f"{r[2]:.2f}x" + (f" ({s[2][0]:.2f}-{s[2][1]:.2f})" if args.runs > 1 else "")
                        for r, s in ratios)
    worst = "worst volume's median over the runs" if args.runs > 1 else "worst"
    lines += ["", f"Thread scaling 1 -> 2 threads: {scaling}.", "",
              "Targets (issue: meshes and slices): at least 2x faster than Flying Edges with 2 threads "
              f"({worst} {fe:.2f}x: {verdict(fe >= 2)}), 20x faster than scikit-image ({worst} {sk:.1f}x: "
              f"{verdict(sk >= 20)}), 1 -> 2 threads at least 1.8x ({worst} {sc:.2f}x: {verdict(sc >= 1.8)}).",
              "", "## Slices", "",
              f"512 x 512 oblique trilinear slice of engine.nii.gz: voxray {t['v1'] * 1e3:.1f} ms, "
              f"scipy.ndimage.map_coordinates(order=1) {t['mc'] * 1e3:.1f} ms: {t['mc'] / t['v1']:.2f}x "
              f"(target 5x: {'met' if t['mc'] / t['v1'] >= 5 else 'not met yet'}).", ""]
    # Load balance of the slab partitions, from each slab's measured cost (median of 3).
    runs = [voxray._core._mc_slab_times(vol.data, 100.0) for _ in range(3)]
    slab_times = [statistics.median(r[i] for r in runs) for i in range(len(runs[0]))]
    share = schedules(slab_times)
    lines += ["## Load balance of marching cubes", "",
              f"engine.nii.gz at level 100: {len(slab_times)} slabs of cells along z, each timed alone "
              f"(median of 3; {min(slab_times) * 1e3:.2f} to {max(slab_times) * 1e3:.2f} ms), scheduled on 2 "
              "workers. The share of worker time spent waiting for the slowest:", "",
              "| partition | waiting |", "| --- | --- |",
              f"| static (two contiguous halves) | {share['static'] * 100:.1f} % |",
              f"| interleaved slabs | {share['interleaved'] * 100:.1f} % |",
              f"| dynamic (voxray's: rayon, slab by slab) | {share['dynamic'] * 100:.1f} % |", ""]
    text = "\n".join(lines) + "\n"
    write_section(Path(args.out), "bench_geometry", text)
    print(text)


if __name__ == "__main__":
    main()
