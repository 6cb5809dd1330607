"""The ``voxray`` command's parser: every subcommand and its flags."""

from __future__ import annotations

import argparse

from ._args import _Parser, _add_camera_args, _add_input_args, _add_render_options
from ._data import _cmd_contour, _cmd_convert, _cmd_info, _cmd_mesh, _cmd_slice
from ._demo import _cmd_demo, _cmd_view
from ._render import _cmd_movie, _cmd_render


def _parser() -> argparse.ArgumentParser:
    from voxray.colormaps import COLORMAPS
    from voxray.render import COLOR_MODES, MODES
    from voxray.transfer import PRESETS

    p = _Parser(
        prog="voxray",
        description="Volume visualization on CPU cores. Inputs: NIfTI, NRRD, MetaImage, TIFF stacks, DICOM "
        "series, zarr / OME-Zarr, folders of slices, raw, .npy, or sample:NAME "
        "(ball, ellipsoid, shepp-logan, marschner-lobb, orientation).",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    r = sub.add_parser("render", help="render a projection to an image file",
                       description="Ray-cast a projection. PNG gets 8 bits (window/level or the image's range); "
                       ".npy and .tif keep the raw float32 values.")
    r.add_argument("input", nargs="?", help="volume file or sample:NAME (or give --scene)")
    r.add_argument("-o", "--output", required=True, help="output image: .png, .npy, .tif")
    r.add_argument("--scene", metavar="FILE.json", help="render a scene file (as the viewer saves it); --size overrides its size")
    r.add_argument("--mode", default="mip", choices=MODES + COLOR_MODES,
                   help="what each ray computes (default mip); dvr and iso give colour images")
    r.add_argument("--tf", metavar="FILE.json", help="dvr: transfer function file, 1D or 2D (default: --preset grey)")
    r.add_argument("--preset", choices=PRESETS, help="dvr: a built-in transfer function (CT ones in HU)")
    r.add_argument("--label-table", metavar="FILE",
                   help="dvr of a label map: each label in its colour from FILE (ITK-SNAP, FreeSurfer LUT, NiiVue "
                        "JSON) or 'default' (distinct colours); nearest sampling")
    lay = r.add_argument_group("layers (dvr: drawn with the input in one ray pass, each on its own grid)")
    lay.add_argument("--labels", metavar="FILE", help="a label map drawn in its colours (--label-table, else distinct)")
    lay.add_argument("--overlay", metavar="FILE", help="a second volume over the input (a statistical map, PET)")
    lay.add_argument("--overlay-colormap", default="hot", help="the overlay's colormap (default hot) or a channel "
                     "colour (green, magenta, cyan, yellow, red, blue, white)")
    lay.add_argument("--overlay-threshold", metavar="T|LO,HI",
                     help="overlay values between the thresholds are clear (T: -T,T for signed maps)")
    lay.add_argument("--overlay-window", metavar="LO,HI", help="overlay values mapped onto its colormap")
    lay.add_argument("--overlay-opacity", type=float, default=1.0, help="the overlay's opacity (default 1)")
    lay.add_argument("--channels", metavar="C,C,...|all",
                     help="the input's channels as layers, each in a channel colour (green, magenta, cyan, ...); "
                          "with --blend additive (microscopy's default) or max")
    lay.add_argument("--blend", default="over", choices=("over", "additive", "max", "color"),
                     help="how the layers combine (default over: in depth order); color, with --channels: the "
                          "channels are a colour volume's red, green, blue (and opacity), as in an RGB(A) NIfTI")
    _add_render_options(r)
    r.add_argument("--colormap", choices=COLORMAPS, help="PNG of a projection: colormap (default grey)")
    r.add_argument("--dask", metavar="SPEC",
                   help="render brick by brick on Dask: local, local:N (N worker processes) or tcp://HOST:PORT")
    r.add_argument("--bricked", action="store_true",
                   help="render brick by brick in this process (bounded memory for zarr inputs)")
    r.add_argument("--brick", type=int, default=128, help="with --dask or --bricked: voxels per brick side (default 128)")
    r.add_argument("--mesh-level", type=float, metavar="LEVEL",
                   help="instead: extract the isosurface at LEVEL and draw it shaded (PNG)")
    r.add_argument("--size", help="image size N or WxH in pixels (default 512)")
    r.add_argument("--window", type=float, help="PNG window width (with --level)")
    r.add_argument("--level", type=float, help="PNG window centre (with --window)")
    r.add_argument("--depth", metavar="FILE", help="also write the depth of the extreme (mip, minip) to FILE (.npy, .tif)")
    fig = r.add_argument_group("figure (drawn on the PNG)")
    fig.add_argument("--colorbar", action="store_true", help="projections: the colormap with the window's values")
    fig.add_argument("--scale-bar", action="store_true", help="orthographic: a bar of a round length in world units")
    fig.add_argument("--triad", action="store_true", help="the world axes (x, y, z; R, A, S for medical files)")
    r.add_argument("--background", default="0",
                   help="projections: value where rays miss; dvr, iso: grey, R,G,B in 0..1, or 'none' for "
                        "a transparent PNG (default 0)")
    r.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(r)
    _add_camera_args(r)
    r.set_defaults(func=_cmd_render)

    mv = sub.add_parser("movie", help="a turntable, sweep or keyframe animation as MP4, WebM, GIF or PNGs",
                        description="Render a movie headless: a turntable (default, 72 frames), an elevation or "
                        "slice sweep, a moving clip plane, or keyframes between scene files "
                        "(voxray movie a.json b.json --frames 49 -o anim.mp4). Each frame is rendered once and "
                        "streamed to the encoder; the file takes its name only when complete.")
    mv.add_argument("inputs", nargs="+", metavar="INPUT", help="a volume (or sample:NAME), or scene files (.json)")
    mv.add_argument("-o", "--output", required=True,
                    help="output: .mp4 (H.264), .webm (VP9), .gif (looping), or a folder of PNG frames")
    mv.add_argument("--turntable", type=int, metavar="N", help="N frames turning by --degrees (default 72)")
    mv.add_argument("--degrees", type=float, default=360.0, help="turntable: degrees in all (default 360)")
    mv.add_argument("--axis", default="up", choices=("up", "x", "y", "z"),
                    help="turntable: the camera's up axis (an orbit), or a world axis the volume turns about")
    mv.add_argument("--sweep", choices=("elevation", "z", "y", "x", "time"),
                    help="the camera's elevation, slices along an array axis, or the frames of a 4D series")
    mv.add_argument("--range", dest="sweep_range", metavar="FROM,TO",
                    help="sweep: elevations in degrees (default -90,90) or slice indices (default all)")
    mv.add_argument("--clip", choices=("x", "y", "z"), help="a clip plane moving through the volume along a world axis")
    mv.add_argument("--frames", type=int, help="frames of a sweep, clip or keyframe movie")
    mv.add_argument("--fps", type=float, default=24.0, help="frames per second (default 24)")
    mv.add_argument("--quality", type=int, default=8, help="video quality 0-10, 10 best (default 8)")
    mv.add_argument("--size", help="frame size N or WxH in pixels (default: the scene's, or 512)")
    mv.add_argument("--dask", metavar="SPEC", help="render the frames on Dask: local, local:N or tcp://HOST:PORT")
    mv.add_argument("--mode", default="mip", choices=MODES + COLOR_MODES, help="what each ray computes (default mip)")
    mv.add_argument("--tf", metavar="FILE.json", help="dvr: transfer function file")
    mv.add_argument("--preset", choices=PRESETS, help="dvr: a built-in transfer function")
    _add_render_options(mv)
    mv.add_argument("--colormap", choices=COLORMAPS, help="projections and slices: colormap (default grey)")
    mv.add_argument("--window", type=float, help="window width (with --level; default: the first frame's range)")
    mv.add_argument("--level", type=float, help="window centre (with --window)")
    mv.add_argument("--background", default="0", help="as for render (default 0)")
    mv.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(mv)
    _add_camera_args(mv)
    mv.set_defaults(func=_cmd_movie)

    i = sub.add_parser("info", help="describe a volume", description="Print shape, type, geometry and values of a volume.")
    i.add_argument("input", help="volume file or sample:NAME")
    i.add_argument("--labels", action="store_true", help="a label map: per-label voxels, volume and centroid")
    i.add_argument("--lut", metavar="FILE", help="with --labels: colour table for the names")
    _add_input_args(i)
    i.set_defaults(func=_cmd_info)

    m = sub.add_parser("mesh", help="extract an isosurface mesh (marching cubes)",
                       description="Extract the surface where the volume crosses LEVEL, in world coordinates, "
                       "write it as binary STL, binary PLY with normals, or OBJ, and print its statistics.")
    m.add_argument("input", help="volume file, folder or sample:NAME")
    m.add_argument("-o", "--output", required=True, help="output mesh: .stl, .ply, .obj")
    m.add_argument("--iso-level", type=float, help="iso level (default: the middle of the value range)")
    m.add_argument("--level", type=float, help=argparse.SUPPRESS)  # the old name of --iso-level
    m.add_argument("--threads", type=int, help="worker threads (default $VOXRAY_THREADS or all cores)")
    m.add_argument("--labels", action="store_true",
                   help="a label map: one watertight surface per label (neighbours share their boundary vertices); "
                        "-o FILE.ply holds them all with a label per face, -o FOLDER one file each")
    m.add_argument("--only", metavar="A,B,...", help="with --labels: these labels only")
    m.add_argument("--lut", metavar="FILE", help="with --labels: colour table (ITK-SNAP, FreeSurfer LUT, NiiVue JSON) "
                                                "for the names")
    m.add_argument("--cap", action="store_true",
                   help="close the surface where the object meets the volume's box (flat caps on its faces)")
    m.add_argument("--max-triangles", type=int, default=1 << 28,
                   help="refuse a mesh with more triangles (default 2^28)")
    m.add_argument("--dask", metavar="SPEC", help="mesh brick by brick on Dask: local, local:N or tcp://HOST:PORT")
    m.add_argument("--bricked", action="store_true", help="mesh brick by brick in this process")
    m.add_argument("--brick", type=int, default=128, help="with --dask or --bricked: voxels per brick side")
    m.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(m)
    m.set_defaults(func=_cmd_mesh)

    sl = sub.add_parser("slice", help="cut a slice (axis-aligned or oblique, thin or a thick slab)",
                        description="Sample the volume on a plane: --axis z|y|x with --index or --position "
                        "(array layout), or --point and --normal (world x,y,z). PNG gets 8 bits; .npy and .tif "
                        "keep float32 values.")
    sl.add_argument("input", help="volume file, folder or sample:NAME")
    sl.add_argument("-o", "--output", required=True, help="output image: .png, .npy, .tif")
    sl.add_argument("--axis", help="z, y or x (array axes)")
    sl.add_argument("--index", type=int, help="voxel index along --axis")
    sl.add_argument("--position", type=float, help="world distance from the origin along --axis")
    sl.add_argument("--point", metavar="X,Y,Z", help="oblique: a world point on the plane (the image centre)")
    sl.add_argument("--normal", metavar="A,B,C", help="oblique: the plane's normal (viewing direction)")
    sl.add_argument("--up", metavar="A,B,C", help="oblique: world direction shown upward")
    sl.add_argument("--pixel-size", type=float, help="oblique: world size of a pixel (default: smallest spacing)")
    sl.add_argument("--size", help="oblique: N or WxH pixels (default: covers the volume)")
    sl.add_argument("--interpolation", default="trilinear", choices=("nearest", "trilinear"))
    sl.add_argument("--thickness", type=float, help="thick slab of this world thickness")
    sl.add_argument("--slab", default="max", choices=("max", "min", "mean"), help="slab reduction (default max)")
    sl.add_argument("--window", type=float, help="PNG window width (with --level)")
    sl.add_argument("--level", type=float, help="PNG window centre (with --window)")
    sl.add_argument("--colormap", choices=COLORMAPS, help="PNG colormap (default grey)")
    sl.add_argument("--threads", type=int, help="worker threads (default $VOXRAY_THREADS or all cores)")
    sl.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(sl)
    sl.set_defaults(func=_cmd_slice)

    ct = sub.add_parser("contour", help="contour lines on a slice, as SVG or GeoJSON",
                        description="Trace contour lines (marching squares, asymptotic decider) on a slice and "
                        "write them as SVG over the slice image, or GeoJSON in world coordinates.")
    ct.add_argument("input", help="volume file, folder or sample:NAME")
    ct.add_argument("-o", "--output", required=True, help="output: .svg, .geojson")
    ct.add_argument("--levels", required=True, help="comma-separated levels")
    ct.add_argument("--axis", help="z, y or x (array axes)")
    ct.add_argument("--index", type=int, help="voxel index along --axis")
    ct.add_argument("--position", type=float, help="world distance from the origin along --axis")
    ct.add_argument("--point", metavar="X,Y,Z", help="oblique: a world point on the plane")
    ct.add_argument("--normal", metavar="A,B,C", help="oblique: the plane's normal")
    ct.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(ct)
    ct.set_defaults(func=_cmd_contour)

    c = sub.add_parser("convert", help="convert a volume to another format",
                       description="Read any supported input and write .nii, .nii.gz, .nrrd, .zarr (OME-Zarr), "
                       ".raw (with a .raw.json sidecar) or .npy, keeping values and geometry.")
    c.add_argument("input", help="volume file, folder or sample:NAME")
    c.add_argument("output", help="output file; the type follows the suffix")
    c.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(c)
    c.set_defaults(func=_cmd_convert)

    v = sub.add_parser("view", help="interactive viewer in the browser",
                       description="Serve an interactive viewer on this machine; rendering runs in voxray's core. "
                       "The printed URL holds a per-run token; requests without it are refused.")
    v.add_argument("input", nargs="?", help="volume file or sample:NAME (default sample:shepp-logan)")
    v.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; still token-protected)")
    v.add_argument("--port", type=int, default=0, help="port (default: any free one)")
    v.add_argument("--root", help="folder the page may open files from (default: the input's folder)")
    v.add_argument("--no-browser", action="store_true", help="do not open a browser")
    v.add_argument("--threads", type=int, help="worker threads per frame")
    v.add_argument("--idle-timeout", type=float, default=20.0,
                   help="seconds before a connection that sends nothing is closed (default 20)")
    v.set_defaults(func=_cmd_view)

    d = sub.add_parser("demo", help="render every built-in sample in every mode, with meshes, slices, contours",
                       description="Render the built-in phantoms in every mode from two views, extract and draw "
                       "an isosurface, cut a slice and trace its contours, into a folder.")
    d.add_argument("input", nargs="?", help="a real volume to render too (default: ../shared/data/engine.nii.gz "
                                           "when it is there)")
    d.add_argument("-o", "--output", default="voxray-demo", help="folder to write into (default ./voxray-demo)")
    d.add_argument("--size", default="256", help="image size (default 256)")
    d.add_argument("--threads", type=int, help="worker threads")
    d.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    d.set_defaults(func=_cmd_demo)
    return p
