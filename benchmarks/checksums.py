"""Checksums of a fixed list of renders, meshes, slices and contours, to show that a change
meant to leave every picture alone (a refactoring) does.

Record before the change, check after::

    python benchmarks/checksums.py --write benchmarks/out/before.json
    python benchmarks/checksums.py --check benchmarks/out/before.json

Each entry is the SHA-256 of the result's bytes (float32 values, RGBA, depth, mesh arrays).
The list covers every mode and option family on the built-in phantoms, synthetic volumes of
every voxel type and geometry (anisotropic, tilted, perspective), and the shared real data
where it is present. These are not tests: nothing says the recorded pictures are right,
only that a change kept them; the test suite's oracles say what is right.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

import voxray
from voxray import Camera, TransferFunction, TransferFunction2D, Volume

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:24]


def volumes() -> dict[str, Volume]:
    out = {
        "shepp": voxray.phantoms.shepp_logan(64),
        "orientation": voxray.phantoms.orientation(48),
        "ml": voxray.phantoms.marschner_lobb(41),
        "ball": voxray.phantoms.ball(40),
    }
    base = voxray.phantoms.shepp_logan(56).data
    tilt = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    out["u8"] = Volume((base * 250).clip(0, 255).astype(np.uint8))
    out["u16-aniso"] = Volume((base * 3000).astype(np.uint16), spacing=(2.5, 0.7, 0.7))
    out["i16-tilted"] = Volume((base * 2000 - 1000).astype(np.int16), spacing=(1.0, 0.9, 1.2),
                               origin=(5.0, -3.0, 2.0), direction=tilt)
    out["f32-nan"] = Volume(np.where(base > 0.9, np.nan, base).astype(np.float32))
    for name in ("engine.nii.gz", "CT_AVM.nii.gz", "chris_MRA.nii.gz"):
        if (DATA / name).exists():
            out[name.split(".")[0]] = voxray.load(DATA / name)
    if (DATA / "dicom-mr-head").is_dir():
        out["dicom-head"] = voxray.load(DATA / "dicom-mr-head")
    return out


def tf_for(vol: Volume) -> TransferFunction:
    lo, hi = (float(v) for v in vol.value_range())
    span = hi - lo or 1.0
    return TransferFunction([(lo, 0, 0, 0, 0), (lo + 0.3 * span, 0.2, 0.4, 0.9, 0.0),
                             (lo + 0.6 * span, 1, 0.7, 0.3, 0.4), (hi, 1, 1, 1, 0.9)])


VIEWS = [dict(azimuth=30, elevation=20), dict(azimuth=90), dict(elevation=-90), dict()]


def renders(name: str, vol: Volume, big: bool) -> dict[str, str]:
    out = {}
    size = 48 if big else 64
    lo, hi = (float(v) for v in vol.value_range())
    level = lo + 0.45 * (hi - lo)
    tf = tf_for(vol)
    for k, view in enumerate(VIEWS):
        cam = Camera(**view)
        for mode in ("xray", "mip", "minip", "average"):
            img = voxray.render(vol, mode, camera=cam, size=size, depth=mode in ("mip", "minip"))
            out[f"{name}/{mode}/v{k}"] = digest(img.values, img.depth, img.hit)
        for shade in (False, True):
            img = voxray.render(vol, "dvr", camera=cam, size=size, transfer_function=tf, shade=shade)
            out[f"{name}/dvr{'-shaded' if shade else ''}/v{k}"] = digest(img.values, img.depth)
        img = voxray.render(vol, "iso", camera=cam, size=size, iso_level=level)
        out[f"{name}/iso/v{k}"] = digest(img.values, img.depth)
    if big:
        return out
    cam = Camera(azimuth=30, elevation=20)
    persp = Camera(azimuth=-40, elevation=15, projection="perspective", fov=40, zoom=1.3)
    variants = {
        "noskip": dict(skipping=False),
        "nearest": dict(interpolation="nearest"),
        "jitter": dict(jitter=7),
        "step": dict(step=0.37),
        "threads1": dict(threads=1),
        "clip": dict(clip_planes=[(vol.center, (1.0, 0.3, -0.2))]),
    }
    for vname, kw in variants.items():
        for mode in ("xray", "mip", "minip"):
            img = voxray.render(vol, mode, camera=cam, size=size, **kw)
            out[f"{name}/{mode}/{vname}"] = digest(img.values, img.hit)
        img = voxray.render(vol, "dvr", camera=cam, size=size, transfer_function=tf, shade=True, **kw)
        out[f"{name}/dvr/{vname}"] = digest(img.values, img.depth)
        img = voxray.render(vol, "iso", camera=cam, size=size, iso_level=level, **kw)
        out[f"{name}/iso/{vname}"] = digest(img.values, img.depth)
    for mode in ("xray", "mip", "average"):
        img = voxray.render(vol, mode, camera=persp, size=size)
        out[f"{name}/{mode}/persp"] = digest(img.values)
    dvr_variants = {
        "persp": dict(camera=persp, shade=True),
        "pre": dict(camera=cam, preintegrate=True),
        "pre-shaded": dict(camera=cam, preintegrate=True, shade=True),
        "light": dict(camera=cam, shade=True, light=(1, 2, 3), lighting=(0.1, 0.6, 0.5, 12.5)),
        "stop": dict(camera=cam, early_stop=0.8),
        "nostop": dict(camera=cam, early_stop=1.0, shade=True),
        "box": dict(camera=cam, box=True),
        "crop": dict(camera=cam, crop=tuple(np.ravel([[c - 5, c + 40] for c in vol.center]))),
    }
    for vname, kw in dvr_variants.items():
        img = voxray.render(vol, "dvr", size=size, transfer_function=tf, **kw)
        out[f"{name}/dvr/{vname}"] = digest(img.values, img.depth)
    tf2 = TransferFunction2D([{"value": [level, hi], "gradient": [0.0, None], "color": [1, 0.8, 0.6],
                               "opacity": 0.3}])
    img = voxray.render(vol, "dvr", camera=cam, size=size, transfer_function=tf2, shade=True)
    out[f"{name}/dvr/2d"] = digest(img.values, img.depth)
    img = voxray.render(vol, "iso", camera=persp, size=size, iso_level=level, box=True)
    out[f"{name}/iso/persp-box"] = digest(img.values, img.depth)
    # Meshes, mesh renders, a mesh inside the volume.
    mesh = voxray.isosurface(vol, level)
    out[f"{name}/mesh"] = digest(mesh.vertices, mesh.normals, mesh.faces)
    mr = voxray.render_mesh(mesh, camera=cam, size=size, volume=vol)
    out[f"{name}/mesh-render"] = digest(mr.rgba if hasattr(mr, "rgba") else np.asarray(mr.values), mr.depth)
    img = voxray.render(vol, "dvr", camera=cam, size=size, transfer_function=tf, mesh=mesh)
    out[f"{name}/dvr/mesh"] = digest(img.values, img.depth)
    # Slices, slabs and contours.
    sl = voxray.slice(vol, axis="z", index=vol.shape[0] // 2)
    out[f"{name}/slice/z"] = digest(sl.values)
    sl = voxray.slice(vol, point=vol.center, normal=(0.2, 0.5, 1.0), thickness=6.0, slab="mean")
    out[f"{name}/slice/slab"] = digest(sl.values)
    lines = voxray.contours(voxray.slice(vol, axis="y", index=vol.shape[1] // 2).values, level)
    out[f"{name}/contours"] = digest(*[c.points for c in lines]) if lines else "none"
    # Brick by brick (the partial images and their compositing).
    from voxray import distributed

    for mode, kw in (("mip", {}), ("xray", {}), ("dvr", dict(transfer_function=tf, step=0.5))):
        img = distributed.render(vol, mode, camera=cam, size=size, brick=24, **kw)
        out[f"{name}/bricks/{mode}"] = digest(img.values)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", type=Path)
    g.add_argument("--check", type=Path)
    args = ap.parse_args(argv)
    out: dict[str, str] = {}
    for name, vol in volumes().items():
        big = vol.data.size > 4_000_000
        out.update(renders(name, vol, big))
        print(f"{name}: {sum(k.startswith(name + '/') for k in out)} checksums", file=sys.stderr)
    if args.write:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(json.dumps(out, indent=1, sort_keys=True))
        print(f"wrote {len(out)} checksums to {args.write}")
        return 0
    want = json.loads(args.check.read_text())
    changed = sorted(k for k in want if out.get(k) != want[k])
    missing = sorted(set(want) - set(out))
    print(f"{len(want) - len(changed)} of {len(want)} identical; {len(changed)} changed"
          + (f" ({len(missing)} missing)" if missing else ""))
    for k in changed[:60]:
        print(f"  changed: {k}")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main())
