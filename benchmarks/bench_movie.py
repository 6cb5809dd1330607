"""Movies end to end: a 360-frame 512 x 512 turntable MP4 of engine.nii.gz (MIP and shaded DVR),
frames per second of ``voxray.movie`` against rendering the same frames alone (no encoding),
so the encoder's share of the time shows. Frames one after another on all cores, and fanned
out two at a time on one core each.

Run: python benchmarks/bench_movie.py [--rounds 3] [--frames 360] [--out BENCHMARKS.md]

Timing: per cell, the median over ``--rounds`` rounds, each running every contender once in an
order shuffled afresh (see common.rounds). Writes its section of BENCHMARKS.md on a full run
(360 frames) or with ``--out``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import voxray  # noqa: E402
from voxray import Camera, TransferFunction  # noqa: E402
from voxray.animation import frame_jobs, frames  # noqa: E402

from common import DEFAULT_DATA, DEFAULT_OUT, rounds, write_section  # noqa: E402

SIZE = 512
METAL = TransferFunction([(0, 0, 0, 0, 0), (70, 0, 0, 0, 0), (90, 0.8, 0.5, 0.3, 0.3), (160, 0.9, 0.8, 0.7, 0.6),
                          (255, 1, 1, 1, 0.9)])
MODES = {"mip": {"mode": "mip"}, "dvr-shaded": {"mode": "dvr", "transfer_function": METAL, "shade": True}}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=360)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else (DEFAULT_OUT if args.frames == 360 else None)
    engine = voxray.load(Path(args.data) / "engine.nii.gz")
    _ = engine.data
    tmp = Path(tempfile.mkdtemp())
    rows = []
    for name, kw in MODES.items():
        vol, size, jobs = frame_jobs(engine, turntable=args.frames, size=SIZE, camera=Camera(elevation=20), **kw)

        def alone(threads=None):
            for _ in frames(vol, jobs, size, threads=threads):
                pass

        def movie(threads=None):
            voxray.movie(engine, tmp / f"{name}.mp4", turntable=args.frames, size=SIZE, camera=Camera(elevation=20),
                         threads=threads, **kw)

        med = rounds({"alone": alone, "movie": movie, "alone2": lambda: alone(2), "movie2": lambda: movie(2)},
                     args.rounds)
        for label, a, m in (("one frame at a time", "alone", "movie"), ("two frames at once", "alone2", "movie2")):
            fa, fm = args.frames / med[a], args.frames / med[m]
            share = 1 - med[a] / med[m]
            rows.append(f"| {name} | {label} | {fa:.1f} | {fm:.1f} | {100 * share:.0f} % |")
            print(rows[-1], file=sys.stderr)
    mp4 = tmp / "mip.mp4"
    text = "\n".join([
        "## Movies",
        "",
        f"Command: `python benchmarks/bench_movie.py --rounds {args.rounds} --frames {args.frames}`",
        "",
        f"A {args.frames}-frame {SIZE} x {SIZE} turntable of engine.nii.gz (elevation 20) written as H.264 MP4 "
        "(PyAV, quality 8), against rendering the same frames alone. Frames per second, the median of "
        f"{args.rounds} interleaved rounds; the encoder's share is 1 - alone / movie. Target: under 20 %.",
        "",
        "| mode | frames | frames alone (fps) | movie end to end (fps) | encoder's share |",
        "| --- | --- | --- | --- | --- |",
        *rows,
        "",
        f"The MIP movie is {mp4.stat().st_size / 1e6:.1f} MB." if mp4.exists() else "",
    ])
    print(text)
    if out is not None:
        write_section(out, "bench_movie", text)


if __name__ == "__main__":
    main()
