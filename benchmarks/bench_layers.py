"""Layers: what a second volume, more channels and label surfaces cost, 512 x 512, 2 threads.

- Fused DVR: spmMotor (2 mm, its own grid) over spm152 (0.74 mm) in the left view, against
  spm152 alone, both by ``render_layers`` (the same integrator) and by ``voxray.render``
  (the single-volume engine with its skipping and vector kernels).
- Four channels: four copies of engine.nii.gz as channels (max blend, each its own colour),
  against one.
- Label surfaces: the AllenAtlas as shaded label surfaces (its NiiVue colour table).

Run: python benchmarks/bench_layers.py [--rounds 7] [--out BENCHMARKS.md]

Timing: the median over ``--rounds`` rounds, each running every contender once in an order
shuffled afresh (see common.rounds).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import voxray  # noqa: E402
from voxray import Camera, TransferFunction  # noqa: E402
from voxray.labels import read_label_table  # noqa: E402
from voxray.layers import Layer, render_layers  # noqa: E402

from common import DEFAULT_DATA, DEFAULT_OUT, machine_line, rounds, write_section  # noqa: E402

SIZE = 512
THREADS = 2
GREY = TransferFunction([(0, 0, 0, 0, 0), (40, 0, 0, 0, 0), (255, 1, 1, 1, 0.08)])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    args = ap.parse_args(argv)
    data = Path(args.data)
    kw = dict(size=SIZE, threads=THREADS)

    t1 = voxray.load(data / "spm152.nii.gz")
    tmap = voxray.load(data / "spmMotor.nii.gz")
    left = Camera.anatomical("left")
    base = Layer(t1, transfer_function=GREY)
    over = Layer(tmap, colormap="hot", threshold=3.0, window=(-7.0, 12.0))
    fused = rounds({
        "render": lambda: voxray.render(t1, "dvr", camera=left, transfer_function=GREY, **kw),
        "one layer": lambda: render_layers([base], left, **kw),
        "two layers": lambda: render_layers([base, over], left, **kw),
    }, args.rounds)

    engine = voxray.load(data / "engine.nii.gz")
    cam = Camera(azimuth=30, elevation=20)
    colours = ("green", "magenta", "cyan", "yellow")
    chans = [Layer(engine, colormap=c, window=(40.0 + 20 * i, 255.0)) for i, c in enumerate(colours)]
    channels = rounds({
        "one": lambda: render_layers(chans[:1], cam, blend="max", **kw),
        "four": lambda: render_layers(chans, cam, blend="max", **kw),
    }, args.rounds)

    atlas = voxray.load(data / "AllenAtlas.nii.gz")
    table = read_label_table(data / "AllenAtlas.json")
    surf = Layer(atlas, labels=table, surface=True)
    labels = rounds({"surfaces": lambda: render_layers([surf], left, **kw)}, args.rounds)

    ms = {k: v * 1e3 for k, v in {**{f"fused {k}": v for k, v in fused.items()},
                                  **{f"channels {k}": v for k, v in channels.items()}, **labels}.items()}
    r_layers = fused["two layers"] / fused["one layer"]
    r_render = fused["two layers"] / fused["render"]
    r_chan = channels["four"] / channels["one"]
    ok = lambda met: "met" if met else "not met"  # noqa: E731
    lines = [
        "## Layers",
        "",
        f"Produced by `python benchmarks/bench_layers.py --rounds {args.rounds}` (see its docstring for the setup).",
        "",
        machine_line(),
        "",
        f"{SIZE} x {SIZE} pixels, {THREADS} threads, median of {args.rounds} interleaved rounds.",
        "",
        "| render | ms |",
        "| --- | --- |",
        f"| spm152 alone, `voxray.render` (dvr) | {ms['fused render']:.0f} |",
        f"| spm152 alone, `render_layers` | {ms['fused one layer']:.0f} |",
        f"| spm152 + spmMotor fused (`over`) | {ms['fused two layers']:.0f} |",
        f"| engine, one channel (`max`) | {ms['channels one']:.0f} |",
        f"| engine, four channels (`max`) | {ms['channels four']:.0f} |",
        f"| AllenAtlas label surfaces | {ms['surfaces']:.0f} |",
        "",
        "Targets (issue: layers):",
        "",
        f"- two-layer fused DVR at most 1.7x the base alone: {r_layers:.2f}x the base in the same integrator "
        f"({ok(r_layers <= 1.7)}), {r_render:.2f}x the base by the single-volume engine "
        f"({ok(r_render <= 1.7)}: both skip transparent blocks and take eight samples at once through the "
        f"vector kernels, but that engine batches six chunks so that their gathers overlap and composites a "
        f"chunk's lanes as one scan, where the layers integrator composites them one by one, in order, so "
        f"that every pixel equals the sample-by-sample render's);",
        f"- four-channel MIP at most 3x one channel: {r_chan:.2f}x ({ok(r_chan <= 3)});",
        f"- AllenAtlas label surfaces under 150 ms: {ms['surfaces']:.0f} ms ({ok(ms['surfaces'] < 150)}).",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    write_section(Path(args.out), "bench_layers", text)


if __name__ == "__main__":
    main()
