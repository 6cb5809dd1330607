"""Render the README's gallery images of the engine CT (run from the repository root):

    python docs/gallery/make_gallery.py [--data ../shared/data]
"""

import argparse
from pathlib import Path

import voxray
from voxray import Camera, TransferFunction, TransferFunction2D

ap = argparse.ArgumentParser()
ap.add_argument("--data", default="../shared/data")
args = ap.parse_args()
out = Path(__file__).resolve().parent
engine = voxray.load(Path(args.data) / "engine.nii.gz")
cam = Camera(azimuth=30, elevation=20)
metal = TransferFunction([(0, 0, 0, 0, 0), (70, 0, 0, 0, 0), (90, 0.8, 0.5, 0.3, 0.3), (160, 0.9, 0.8, 0.7, 0.6),
                          (255, 1, 1, 1, 0.9)])
size = 320
voxray.render(engine, "dvr", camera=cam, size=size, transfer_function=metal, shade=True, box=True).save(
    out / "engine-dvr-box.png")
c = tuple(float(v) for v in engine.center)
voxray.render(engine, "dvr", camera=cam, size=size, transfer_function=metal, shade=True,
              clip_planes=[(c, (-1, 0, -0.3))]).save(out / "engine-dvr-clipped.png")
edges = TransferFunction2D([{"value": [60, 255], "gradient": [30, None], "color": [1, 0.85, 0.6], "opacity": 0.25}])
voxray.render(engine, "dvr", camera=cam, size=size, transfer_function=edges, shade=True).save(
    out / "engine-dvr-2d.png")
voxray.render(engine, "mip", camera=cam, size=size).save(out / "engine-mip-inferno.png", colormap="inferno")
mesh = voxray.isosurface(engine, 150)
fog = TransferFunction([(0, 0.3, 0.5, 1, 0), (40, 0.3, 0.5, 1, 0), (80, 0.3, 0.5, 1, 0.02), (255, 0.3, 0.5, 1, 0.02)])
voxray.render(engine, "dvr", camera=cam, size=size, transfer_function=fog, mesh=mesh).save(
    out / "engine-mesh-in-fog.png")
# The turntable of the README (36 frames, one palette, looping).
voxray.movie(engine, out / "engine-turntable.gif", turntable=36, size=200, fps=12, mode="dvr", transfer_function=metal,
             shade=True, camera=Camera(elevation=20))
print("wrote", ", ".join(p.name for p in sorted(out.glob("engine-*.*"))))

# The named anatomical views (docs/conventions.md) of the DICOM MR head, labelled.
from PIL import Image, ImageDraw  # noqa: E402

head = voxray.load(Path(args.data) / "dicom-mr-head")
views = ["anterior", "posterior", "left", "right", "superior", "inferior"]
tile = 180
sheet = Image.new("RGB", (tile * 3, (tile + 18) * 2), "black")
for k, view in enumerate(views):
    img = voxray.render(head, "dvr", camera=Camera.anatomical(view), size=tile)
    pic = Image.fromarray(img.to_uint8()[..., :3])
    x, y = (k % 3) * tile, (k // 3) * (tile + 18)
    sheet.paste(pic, (x, y + 18))
    ImageDraw.Draw(sheet).text((x + 4, y + 3), f"--view {view}", fill="white")
sheet.save(out / "anatomical-views.png")
print("wrote anatomical-views.png")

# A label map in its own colours (the Allen atlas with its NiiVue table).
from voxray.labels import label_transfer_function, read_label_table  # noqa: E402
import numpy as np  # noqa: E402

atlas = voxray.load(Path(args.data) / "AllenAtlas.nii.gz")
table = read_label_table(Path(args.data) / "AllenAtlas.json")
voxray.render(atlas, "dvr", camera=Camera.anatomical("left"), size=320, interpolation="nearest", shade=True,
              transfer_function=label_transfer_function(table, np.unique(atlas.data))).save(out / "atlas-labels.png")
print("wrote atlas-labels.png")
