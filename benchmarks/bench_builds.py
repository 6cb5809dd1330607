"""Two builds of voxray side by side: the installed one against an older one, on the same renders.

For a change that must not slow anything down (a refactor), build the commit before it into a
folder and compare:

    git worktree add /tmp/old COMMIT
    (cd /tmp/old && pip wheel --no-deps -w /tmp/old-wheel .)
    mkdir /tmp/old-pkg && (cd /tmp/old-pkg && unzip -q /tmp/old-wheel/*.whl)
    python benchmarks/bench_builds.py --old /tmp/old-pkg --label COMMIT

Renders: engine.nii.gz at 512 x 512, azimuth 30, elevation 20: DVR with the opaque and the
faint function of bench_dvr.py, each unshaded and shaded, MIP with 1 and 2 threads, X-ray with
2 threads, and the marching-cubes isosurface at 100. Each build runs in its own process (a
Python process holds one build); the two alternate for ``--pairs`` pairs, each process taking
the median of ``--repeat`` timings per render after one warm-up. The report gives each build's
median over the pairs and the ratio new / old of those medians, with the lowest and highest
pair's ratio.

Only options both builds know are used, so the old build may predate the ``execution=``
argument; a build that has it also times MIP with its workers bound to CPUs (``pin``), which
older builds did by default.

Run: python benchmarks/bench_builds.py --old PKG_DIR [--label NAME] [--pairs 7] [--out BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import DEFAULT_DATA, DEFAULT_OUT, machine_line, write_section  # noqa: E402

SIZE = 512


def child(data: Path, repeat: int) -> dict:
    """The medians (ms) of every render with the build this process imports."""
    import time

    import voxray
    from voxray import Camera

    import bench_dvr

    vol = voxray.load(data / "engine.nii.gz")
    cam = Camera(azimuth=30, elevation=20)

    def med(f) -> float:
        f()
        ts = []
        for _ in range(repeat):
            t = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t)
        return statistics.median(ts) * 1e3

    out = {}
    for name, tf in (("opaque", bench_dvr.OPAQUE), ("faint", bench_dvr.FAINT)):
        for shade in (False, True):
            key = f"DVR {name}{', shaded' if shade else ''}"
            out[key] = med(
                lambda: voxray.render(
                    vol, "dvr", camera=cam, transfer_function=tf, shade=shade, size=SIZE, threads=2
                )
            )
    for threads in (1, 2):
        out[f"MIP, {threads} thread{'s' if threads > 1 else ''}"] = med(
            lambda: voxray.render(vol, "mip", camera=cam, size=SIZE, threads=threads)
        )
    if hasattr(voxray, "Execution"):
        pinned = voxray.Execution(pin=True)
        out["MIP, 2 threads, pinned"] = med(
            lambda: voxray.render(vol, "mip", camera=cam, size=SIZE, threads=2, execution=pinned)
        )
    out["X-ray, 2 threads"] = med(lambda: voxray.render(vol, "xray", camera=cam, size=SIZE, threads=2))
    out["isosurface at 100, 2 threads"] = med(lambda: voxray.isosurface(vol, 100, threads=2))
    return out


def run_build(pkg: str | None, data: Path, repeat: int) -> dict:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    if pkg:
        env["PYTHONPATH"] = pkg
    cmd = [sys.executable, __file__, "--child", "--data", str(data), "--repeat", str(repeat)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--old", help="a folder holding the older build's voxray package")
    ap.add_argument("--label", default="the older build", help="what the older build is (a commit)")
    ap.add_argument("--pairs", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=11)
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    data = Path(args.data)
    if args.child:
        print(json.dumps(child(data, args.repeat)))
        return
    if not args.old or not (Path(args.old) / "voxray").is_dir():
        ap.error("--old must name a folder that holds a voxray package (an unpacked wheel)")
    runs: dict[str, list[dict]] = {"old": [], "new": []}
    for k in range(args.pairs):
        print(f"pair {k + 1} of {args.pairs}", file=sys.stderr)
        runs["old"].append(run_build(args.old, data, args.repeat))
        runs["new"].append(run_build(None, data, args.repeat))
    rows = []
    for key in runs["new"][0]:
        new = [r[key] for r in runs["new"]]
        base = key.replace(", pinned", "")
        old = [r.get(key, r.get(base)) for r in runs["old"]]
        ratios = [n / o for n, o in zip(new, old)]
        mo, mn = statistics.median(old), statistics.median(new)
        rows.append(
            f"| {key} | {mo:.1f} | {mn:.1f} | {mn / mo:.2f} ({min(ratios):.2f}-{max(ratios):.2f}) |"
        )
    text = "\n".join(
        [
            "## Before and after a change",
            "",
            f"Produced by `python benchmarks/bench_builds.py --old PKG --label {args.label} "
            f"--pairs {args.pairs}` (see its docstring for how to build the older package).",
            "",
            machine_line(),
            "",
            f"The installed build against {args.label}, `engine.nii.gz` at {SIZE} x {SIZE}, azimuth 30, "
            f"elevation 20; each build in its own process, alternating for {args.pairs} pairs, "
            f"median of {args.repeat} per render and process. A row marked pinned binds the "
            "new build's workers to CPUs, which the older build did by default; its old figure "
            "is the old build's default render.",
            "",
            f"| render | {args.label} (ms) | installed (ms) | new / old (lowest-highest pair) |",
            "| --- | --- | --- | --- |",
            *rows,
        ]
    )
    print(text)
    write_section(Path(args.out), "bench_builds", text)


if __name__ == "__main__":
    main()
