"""A short run of the fuzz harness (``tests/fuzz/fuzz.py``): mutated files of every format
through ``voxray.load`` and two renders in a memory-limited worker, and some through the CLI.
Every outcome is a success with finite geometry or one voxray error line; the long run is
documented in the harness."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HARNESS = Path(__file__).resolve().parent / "fuzz" / "fuzz.py"


def test_mutated_files_of_every_format_load_or_fail_with_one_line():
    r = subprocess.run([sys.executable, str(HARNESS), "--mutants", "12", "--seed", "1", "--cli-every", "12"],
                       capture_output=True, text=True, timeout=600)
    print(r.stdout)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    table = r.stdout.splitlines()
    formats = {line.split()[0] for line in table[1:] if line and not line[0].isdigit() and "FAILED" not in line}
    for fmt in ("nifti", "nifti-gz", "nrrd", "nrrd-detached", "metaimage", "tiff", "dicom", "zarr", "npy", "raw"):
        assert fmt in formats, (fmt, formats)
    assert " 0 failures" in r.stdout
