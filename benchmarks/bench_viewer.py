"""The viewer's frame times on engine.nii.gz at 512 x 512: interactive (reduced) and full-quality
frames for MIP and DVR over a scripted drag, server-side and on the page.

Server side: a WebSocket client asks for one frame at a time along a 40-step orbit and reads
the server's own render and encode times. On the page: Debian's chromium (Playwright) drags
the mouse across the view; the page records, per frame, the time from sending the request to
showing the frame.

Run: python benchmarks/bench_viewer.py [--runs 3] [--data ../shared/data] [--out BENCHMARKS.md]
(`--runs N` repeats the drags N times and reports the medians over the runs, with their range:
the machine's speed drifts over minutes.)
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import DEFAULT_DATA, DEFAULT_OUT, over_runs, write_section  # noqa: E402

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]
STEPS = 40


def start(path: Path):
    proc = subprocess.Popen([sys.executable, "-m", "voxray.cli", "view", str(path), "--no-browser", "--port", "0"],
                            stdout=subprocess.PIPE, text=True)
    m = re.search(r"http://127\.0\.0\.1:(\d+)/\?token=(\S+)", proc.stdout.readline())
    return proc, int(m.group(1)), m.group(2), m.group(0)


async def server_side(port, token, mode):
    import aiohttp

    scene = {"mode": mode, "size": [512, 512], "transfer_function": {"preset": "grey"}, "shade": mode == "dvr"}
    out = {True: [], False: []}
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(f"ws://127.0.0.1:{port}/ws?token={token}", max_msg_size=1 << 26) as ws:
            await ws.receive()  # info
            for i in range(STEPS + 6):
                interactive = i < STEPS
                cam = {"azimuth": 30 + 3 * i, "elevation": 20}
                await ws.send_str(json.dumps({"type": "render", "id": i, "interactive": interactive,
                                              "scene": dict(scene, camera=cam)}))
                meta = json.loads((await ws.receive()).data)
                await ws.receive()
                if i >= 1:  # the first frame warms the pool up
                    out[interactive].append(meta["total_ms"])
    return {k: statistics.median(v) for k, v in out.items()}


def on_page(url, mode):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=FLAGS)
        pg = b.new_page(viewport={"width": 1300, "height": 800})
        pg.goto(url)
        pg.wait_for_function("window.voxrayViewer && window.voxrayViewer.stats.frames > 0", timeout=60000)
        pg.select_option("#mode", mode)
        if mode == "dvr":
            pg.check("#shade")
        pg.wait_for_timeout(1500)
        pg.evaluate("window.voxrayViewer.stats.latencies = []")
        box = pg.locator("#frame").bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        pg.mouse.move(x, y)
        pg.mouse.down()
        for k in range(STEPS):
            pg.mouse.move(x + 6 * k, y + 2 * k)
            pg.wait_for_timeout(60)
        pg.mouse.up()
        pg.wait_for_function("(s => s.lastFullId === s.lastId)(window.voxrayViewer.stats)", timeout=60000)
        lat = pg.evaluate("window.voxrayViewer.stats.latencies")
        b.close()
    inter = [v for i, v, _ in lat if i]
    full = [v for i, v, _ in lat if not i]
    return (statistics.median(inter) if inter else float("nan"), statistics.median(full) if full else float("nan"),
            len(inter))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--runs", type=int, default=1,
                    help="whole drags to take the median over (the machine's speed drifts over minutes)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        sys.exit("bench: --runs must be at least 1")
    path = Path(args.data) / "engine.nii.gz"
    if not path.exists():
        sys.exit(f"bench: {path} is absent")
    proc, port, token, url = start(path)
    # Per mode, per run: (server interactive, server full, page interactive, page full, frames).
    per_run = {"mip": [], "dvr": []}
    try:
        for run in range(args.runs):
            for mode in per_run:
                server = asyncio.run(server_side(port, token, mode))
                page = on_page(url, mode)
                per_run[mode].append((server[True], server[False], *page))
            if args.runs > 1:
                print(f"run {run + 1} of {args.runs} done", file=sys.stderr)
    finally:
        proc.terminate()
        proc.wait()
    several = args.runs > 1
    # Per mode, per quantity: (median, lowest, highest) over the runs.
    rows = [(mode, [over_runs(r[i] for r in runs) for i in range(5)]) for mode, runs in per_run.items()]

    def cell(stat, digits=0):
        m, lo, hi = stat
        return f"{m:.{digits}f}" + (f" ({lo:.{digits}f}-{hi:.{digits}f})" if several else "")

    lines = [
        "## Viewer frames",
        "",
        f"Produced by `python benchmarks/bench_viewer.py{f' --runs {args.runs}' if several else ''}` "
        "(see its docstring for the setup).",
        "",
        f"`engine.nii.gz` in `voxray view`, 512 x 512 (interactive frames 256 x 256 at twice the step), DVR with the "
        f"grey preset and shading. Medians over a {STEPS}-step drag. Server: render plus PNG encoding. Page: from "
        "sending the request to showing the frame in chromium."
        + (f" Medians over {args.runs} runs, their lowest and highest in parentheses." if several else ""),
        "",
        "| mode | server, interactive (ms) | server, full (ms) | page, interactive (ms) | page, full (ms) | "
        "interactive frames shown |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for mode, stats in rows:
        lines.append(f"| {mode} | " + " | ".join(cell(x) for x in stats) + " |")
    worst_i = max(stats[0][0] for _, stats in rows)
    worst_f = max(stats[1][0] for _, stats in rows)
    worst_p = max(stats[2][0] for _, stats in rows)
    lines += ["", f"Targets (issue: viewer): interactive frames under 50 ms (worst {worst_i:.0f} ms: "
              f"{'met' if worst_i < 50 else 'not met'}), full-quality under 300 ms (worst {worst_f:.0f} ms: "
              f"{'met' if worst_f < 300 else 'not met'}), request to page under 100 ms at the median (worst "
              f"{worst_p:.0f} ms: {'met' if worst_p < 100 else 'not met'})."]
    text = "\n".join(lines) + "\n"
    write_section(Path(args.out), "bench_viewer", text)
    print(text)


if __name__ == "__main__":
    main()
