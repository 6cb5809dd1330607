"""Fuzz voxray's readers and renderers with mutated files of every format.

Each mutant of a seed (``seeds/``, see ``make_seeds.py``) is loaded with ``voxray.load`` and
rendered (MIP and DVR, 24 x 24) in a worker process that runs under a memory limit; the
harness watches each mutant's time. Every outcome must be one of:

- ``ok``: it loaded, with finite geometry, and rendered;
- ``error``: a ``voxray.VoxrayError`` with a one-line message.

Anything else is a failure: another exception (a traceback), a signal (a crash), a timeout,
or running out of the memory allowed. The counts per format and outcome are printed, then each
failure with the mutation that caused it (rerun it with ``--only NAME``).

Mutations: truncation at several points, byte flips (in the header and in the data), header
fields set to 0, negative, huge or NaN (text headers and NIfTI's binary one), compression
damage, and data-file pointers elsewhere (``/dev/zero``, ``../../../../etc/passwd``).

Short run (the test suite): ``python tests/fuzz/fuzz.py --mutants 12``; long run:
``python tests/fuzz/fuzz.py --mutants 400 --seed 2`` (about half an hour on two cores).
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np

SEEDS = Path(__file__).resolve().parent / "seeds"

#: Seconds a mutant may take (load and both renders), and bytes of address space a worker may use.
TIME_LIMIT = 20.0
MEMORY_LIMIT = 3 << 30

_WORKER = r"""
import json, math, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[1]), int(sys.argv[1])))
import numpy as np
import voxray
for line in sys.stdin:
    path = line.strip()
    try:
        vol = voxray.load(path)
        geometry = list(vol.spacing) + list(vol.origin) + list(np.ravel(vol.direction))
        if not all(math.isfinite(v) for v in geometry):
            out = {"outcome": "bad", "what": f"non-finite geometry {geometry}"}
        else:
            voxray.render(vol, "mip", size=24)
            voxray.render(vol, "dvr", size=24)
            out = {"outcome": "ok"}
    except voxray.VoxrayError as e:
        text = str(e)
        out = {"outcome": "error" if text and "\n" not in text.strip() else "bad", "what": text[:300]}
    except MemoryError:
        out = {"outcome": "memory", "what": "MemoryError"}
    except Exception as e:
        out = {"outcome": "bad", "what": f"{type(e).__name__}: {str(e)[:300]}"}
    print(json.dumps(out), flush=True)
"""


def _format(name: str) -> str:
    for suffix, fmt in ((".nii.gz", "nifti-gz"), (".nii", "nifti"), (".nrrd", "nrrd"), (".nhdr", "nrrd-detached"),
                        (".mha", "metaimage"), (".mhd", "metaimage-detached"), (".tif", "tiff"), (".npy", "npy"),
                        (".raw", "raw"), (".zarr", "zarr"), ("dicom", "dicom")):
        if name.endswith(suffix):
            return fmt
    return "other"


def _text_mutants(text: str, rng) -> list[tuple[str, str]]:
    """Header fields of a text header (NRRD, MetaImage) set to bad values, and data-file
    pointers moved elsewhere."""
    out = []
    numbers = list(re.finditer(r"(?<![\w.])-?\d+(\.\d+)?(e[-+]?\d+)?", text))
    for bad in ("0", "-1", "1e308", "nan", "99999999999", "1e-120", "inf"):
        if numbers:
            m = numbers[int(rng.integers(len(numbers)))]
            out.append((f"number {m.group(0)!r}->{bad}", text[:m.start()] + bad + text[m.end():]))
    for target in ("/dev/zero", "../../../../etc/passwd", "/etc/passwd", "missing.raw"):
        for key in ("data file: ", "ElementDataFile = "):
            if key in text:
                out.append((f"data file->{target}", re.sub(re.escape(key) + r"[^\n]*", key + target, text)))
    if "encoding: raw" in text:
        out.append(("encoding raw->gzip", text.replace("encoding: raw", "encoding: gzip")))
    return out


def _nifti_mutants(raw: bytes, rng) -> list[tuple[str, bytes]]:
    """NIfTI-1 header fields (dims, datatype, bitpix, vox_offset, pixdims, scaling, qform) set
    to bad values."""
    fields = {"dim1": (42, "<h"), "dim2": (44, "<h"), "dim3": (46, "<h"), "datatype": (70, "<h"), "bitpix": (72, "<h"),
              "pixdim1": (80, "<f"), "pixdim3": (88, "<f"), "vox_offset": (108, "<f"), "scl_slope": (112, "<f"),
              "qform_code": (252, "<h"), "sform_code": (254, "<h"), "quatern_b": (256, "<f"), "srow_x0": (280, "<f")}
    out = []
    for name, (at, fmt) in fields.items():
        for bad in (0, -1, 32767, 1e30, float("nan")):
            if fmt == "<h" and isinstance(bad, float):
                continue
            b = bytearray(raw)
            b[at:at + struct.calcsize(fmt)] = struct.pack(fmt, bad)
            out.append((f"{name}->{bad}", bytes(b)))
    picks = rng.choice(len(out), size=min(len(out), 10), replace=False)
    return [out[i] for i in picks]


def _byte_mutants(raw: bytes, rng, compressed: bool, flips: int = 4) -> list[tuple[str, bytes]]:
    out = []
    for frac in (0.0, 0.1, 0.5, 0.95):
        n = int(len(raw) * frac)
        out.append((f"truncated at {n} of {len(raw)}", raw[:n]))
    for _ in range(flips):
        b = bytearray(raw)
        at = int(rng.integers(len(b))) if not compressed else int(rng.integers(10, max(11, len(b) - 8)))
        b[at] ^= 0xFF
        out.append((f"byte {at} flipped", bytes(b)))
    for r in range(max(1, flips // 4)):
        b = bytearray(raw)
        head = min(len(b), 400)
        for _ in range(8):
            at = int(rng.integers(head))
            b[at] = int(rng.integers(256))
        out.append((f"header bytes scrambled ({r})", bytes(b)))
    return out


def mutants(seed: int, per_seed: int):
    """``(format, description, materialise)``: materialise(folder) writes the mutant there and
    returns the path to load."""
    rng = np.random.default_rng(seed)
    for src in sorted(SEEDS.iterdir()):
        fmt = _format(src.name)
        if src.name in ("detached.raw", "ball.raw.json"):
            continue
        made = []
        if src.is_dir() and fmt == "zarr":
            meta = src / ".zarray" if (src / ".zarray").exists() else next(src.rglob(".zarray"))
            rel = meta.relative_to(src)
            spec = json.loads(meta.read_text())
            for key, bad in (("shape", [1 << 20] * 3), ("shape", [0, 10, 10]), ("chunks", [1, 1, 1]),
                             ("dtype", "|O"), ("dtype", "<c16"), ("chunks", [0, 0, 0]), ("shape", [-5, 10, 10])):
                changed = dict(spec, **{key: bad})
                made.append((f".zarray {key}->{bad}", ("zarr-meta", rel, json.dumps(changed))))
            chunk = next(p for p in meta.parent.iterdir() if not p.name.startswith("."))
            made.append(("a chunk deleted", ("zarr-delete", chunk.relative_to(src), None)))
            made.append(("a chunk truncated", ("zarr-truncate", chunk.relative_to(src), None)))
        elif src.is_dir():  # DICOM
            files = sorted(src.iterdir())
            for desc, raw in _byte_mutants(files[1].read_bytes(), rng, False, max(4, per_seed // 2)):
                made.append((f"{files[1].name} {desc}", ("dicom", files[1].name, raw)))
        else:
            raw = src.read_bytes()
            if fmt in ("nrrd", "nrrd-detached", "metaimage", "metaimage-detached"):
                cut = raw.find(b"\n\n") if fmt.startswith("nrrd") else raw.find(b"ElementDataFile")
                cut = len(raw) if cut < 0 else raw.find(b"\n", cut + 2) + 1 if fmt.startswith("meta") else cut + 2
                text = raw[:cut].decode("latin-1")
                for desc, t in _text_mutants(text, rng):
                    made.append((desc, ("file", t.encode("latin-1") + raw[cut:])))
            if fmt == "nifti":
                made += [(d, ("file", b)) for d, b in _nifti_mutants(raw, rng)]
            if fmt == "nifti-gz":
                import gzip

                plain = gzip.decompress(raw)
                made += [(d + " (then gzipped)", ("file", gzip.compress(b, mtime=0))) for d, b in
                         _nifti_mutants(plain, rng)]
            flips = max(4, per_seed // 2)
            made += [(d, ("file", b)) for d, b in _byte_mutants(raw, rng, fmt.endswith("gz") or "gz" in src.name, flips)]
        picks = rng.permutation(len(made))[:per_seed]
        for i in picks:
            desc, how = made[i]
            yield fmt, f"{src.name}: {desc}", _materialiser(src, how)


def _materialiser(src: Path, how):
    kind = how[0]

    def make(folder: Path) -> Path:
        for extra in ("detached.raw", "ball.raw.json"):
            shutil.copy(SEEDS / extra, folder / extra)
        if kind == "file":
            path = folder / src.name
            path.write_bytes(how[1])
            return path
        path = folder / src.name
        shutil.copytree(src, path)
        if kind == "dicom":
            (path / how[1]).write_bytes(how[2])
        elif kind == "zarr-meta":
            (path / how[1]).write_text(how[2])
        elif kind == "zarr-delete":
            (path / how[1]).unlink()
        elif kind == "zarr-truncate":
            p = path / how[1]
            p.write_bytes(p.read_bytes()[: max(1, p.stat().st_size // 3)])
        return path

    return make


class Worker:
    """A worker process fed one path at a time; restarted after a crash or a timeout."""

    def __init__(self) -> None:
        self.proc = None
        self.lines: queue.Queue = queue.Queue()

    def _start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER, str(MEMORY_LIMIT)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        self.lines = queue.Queue()
        proc, lines = self.proc, self.lines
        threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout] + [lines.put(None)], daemon=True).start()

    def run(self, path: Path) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        t0 = time.perf_counter()
        self.proc.stdin.write(str(path) + "\n")
        self.proc.stdin.flush()
        try:
            line = self.lines.get(timeout=TIME_LIMIT + 15)  # the first mutant also imports voxray
        except queue.Empty:
            self.proc.kill()
            self.proc = None
            return {"outcome": "timeout", "what": f"no answer in {TIME_LIMIT + 15:.0f} s"}
        if line is None:
            code = self.proc.wait()
            self.proc = None
            return {"outcome": "crash", "what": f"worker died (exit {code})"}
        out = json.loads(line)
        if time.perf_counter() - t0 > TIME_LIMIT:
            out = {"outcome": "timeout", "what": f"took {time.perf_counter() - t0:.1f} s"}
        return out

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(timeout=10)


def cli_outcome(path: Path) -> dict:
    """``voxray info`` and ``voxray render`` of one mutant, as a user runs them: exit 0, or 2
    with exactly one line ``voxray: error: ...`` on stderr."""
    out = tempfile.mktemp(suffix=".png")
    for args in (["info", str(path)], ["render", str(path), "--size", "24", "-q", "-o", out]):
        try:
            r = subprocess.run([sys.executable, "-m", "voxray.cli", *args], capture_output=True, text=True,
                               timeout=TIME_LIMIT + 15)
        except subprocess.TimeoutExpired:
            return {"outcome": "timeout", "what": f"voxray {args[0]}"}
        lines = r.stderr.strip().splitlines()
        if r.returncode == 0 and not lines:
            continue
        if r.returncode == 2 and len(lines) == 1 and lines[0].startswith("voxray: error: "):
            return {"outcome": "error"}
        return {"outcome": "bad", "what": f"voxray {args[0]}: exit {r.returncode}: {r.stderr.strip()[-300:]}"}
    Path(out).unlink(missing_ok=True)
    return {"outcome": "ok"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutants", type=int, default=12, help="mutants per seed file (default 12)")
    ap.add_argument("--seed", type=int, default=1, help="random seed of the mutations")
    ap.add_argument("--only", help="run only mutants whose description contains this")
    ap.add_argument("--cli-every", type=int, default=10, help="also run the CLI on every Nth mutant (0: never)")
    args = ap.parse_args(argv)
    counts: Counter = Counter()
    failures = []
    worker = Worker()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="voxray-fuzz-") as tmp:
        for n, (fmt, desc, make) in enumerate(mutants(args.seed, args.mutants)):
            if args.only and args.only not in desc:
                continue
            folder = Path(tmp) / f"m{n}"
            folder.mkdir()
            path = make(folder)
            out = worker.run(path)
            counts[(fmt, out["outcome"])] += 1
            if out["outcome"] not in ("ok", "error"):
                failures.append((desc, out))
            if args.cli_every and n % args.cli_every == 0:
                cli = cli_outcome(path)
                counts[("(cli) " + fmt, cli["outcome"])] += 1
                if cli["outcome"] not in ("ok", "error"):
                    failures.append((desc + " [cli]", cli))
            shutil.rmtree(folder, ignore_errors=True)
    worker.close()
    formats = sorted({f for f, _ in counts})
    outcomes = ["ok", "error", "bad", "crash", "timeout", "memory"]
    print(f"{'format':<20}" + "".join(f"{o:>9}" for o in outcomes))
    for f in formats:
        print(f"{f:<20}" + "".join(f"{counts[(f, o)]:>9}" for o in outcomes))
    total = sum(counts.values())
    print(f"{total} mutants in {time.perf_counter() - t0:.0f} s: {len(failures)} failures")
    for desc, out in failures:
        print(f"FAILED {desc}: {out['outcome']}: {out.get('what', '')}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
