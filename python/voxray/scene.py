"""Scene files: everything that makes a picture, as one JSON document.

The viewer saves the view it shows as a scene; ``voxray render --scene scene.json --size 2048
-o poster.png`` renders exactly that view from the shell at any size. A scene holds the volume
(``sample:NAME``, or a file: its absolute path in ``volume`` and, where the scene file was
written knowing its own place, the path relative to the scene file in ``volume_relative``;
reading tries the relative one first, so a folder moved with its scenes still works, then the
absolute one), the mode, the camera, the transfer function, window/level and colormap,
clipping, light and the sampling settings::

    {"voxray_scene": 1, "volume": "/data/engine.nii.gz", "volume_relative": "engine.nii.gz",
     "mode": "dvr", "size": [512, 512],
     "camera": {"eye": [...], "target": [...], "up": [0, -1, 0], "zoom": 1.0,
                "projection": "orthographic"},
     "transfer_function": {"preset": "auto"}, "shade": true, ...}

A dvr scene may hold more volumes in ``layers``, drawn with ``volume`` in one ray pass (see
:mod:`voxray.layers`), combined by ``blend``::

    "layers": [{"volume": "seg.nii.gz", "labels": "seg.txt"},
               {"volume": "tmap.nii.gz", "colormap": "hot", "threshold": 3, "opacity": 0.8}],
    "blend": "over"

Each layer's ``volume`` (and ``labels`` file) is found like the scene's own: relative to the
scene file first, then as stored. With ``"blend": "color"`` the volume and its two or three
layers are the red, green, blue (and opacity) components of a colour volume, shown by their own
colours (see :func:`voxray.layers.color_layers`); the layers' other keys do not apply.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from voxray._errors import ParameterError, ReadError

__all__ = ["Scene", "load_scene"]

VERSION = 1
_CAMERA_KEYS = {"azimuth", "elevation", "roll", "rotations", "eye", "target", "up", "projection", "fov", "zoom",
                "view_width", "view"}


def _problem(name: str, message: str) -> ParameterError:
    return ParameterError(f"invalid parameter `scene.{name}`: {message}")


@dataclass
class Scene:
    """A complete description of one picture.

    The render options are those of :func:`voxray.render`, one key per option of
    :data:`voxray.options.RENDER_OPTIONS` (see there), plus ``volume`` (path or
    ``sample:NAME``), ``size``, ``camera`` (a dict of :class:`voxray.Camera` fields),
    ``transfer_function`` (``{"preset": NAME}``, ``{"points": ...}`` or ``{"regions": ...}``),
    and ``window``, ``level``, ``colormap`` for the PNG of projections.

    Examples
    --------
    >>> from voxray.scene import Scene
    >>> s = Scene(volume="sample:ball", mode="mip", size=(32, 32))
    >>> s.render().values.shape
    (32, 32)
    >>> Scene.from_dict(s.to_dict()) == s
    True
    """

    volume: str
    mode: str = "mip"
    size: tuple[int, int] = (512, 512)
    camera: dict = field(default_factory=dict)
    step: float | None = None
    interpolation: str = "trilinear"
    window: float | None = None
    level: float | None = None
    colormap: str | None = None
    transfer_function: dict = field(default_factory=lambda: {"preset": "auto"})
    shade: bool = False
    light: tuple[float, float, float] | None = None
    lighting: tuple[float, float, float, float] = (0.2, 0.7, 0.3, 40.0)
    preintegrate: bool = False
    iso_level: float | None = None
    color: tuple[float, float, float] = (0.9, 0.85, 0.75)
    early_stop: float = 0.99
    clip_planes: list = field(default_factory=list)
    crop: tuple[float, ...] | None = None
    background: Any = 0.0
    box: bool = False
    jitter: int | None = None
    skipping: bool = True
    layers: list = field(default_factory=list)
    blend: str = "over"

    def to_dict(self) -> dict:
        """The JSON form."""
        d = asdict(self)
        d["size"] = list(self.size)
        return {"voxray_scene": VERSION, **d}

    @classmethod
    def from_dict(cls, d: dict, base: str | os.PathLike | None = None) -> "Scene":
        """From the JSON form; a relative volume path is taken relative to ``base``.

        Unknown keys are refused (a misspelt key would otherwise be silently ignored).
        """
        if not isinstance(d, dict):
            raise _problem("", "a scene is a JSON object")
        d = dict(d)
        version = d.pop("voxray_scene", VERSION)
        if version != VERSION:
            raise _problem("voxray_scene", f"version {version!r} is not supported (this is {VERSION})")
        relative = d.pop("volume_relative", None)
        if relative is not None and not isinstance(relative, str):
            raise _problem("volume_relative", "must be a path relative to the scene file")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise _problem(unknown[0], f"unknown key (allowed: {', '.join(sorted(names))})")
        if "volume" not in d or not isinstance(d["volume"], str):
            raise _problem("volume", "missing: give a path or sample:NAME")
        if base is not None and not d["volume"].startswith("sample:"):
            d["volume"] = _volume_path(d["volume"], relative, Path(base))
        if "size" in d:
            from voxray.render import _size

            try:
                size = d["size"]
                if not isinstance(size, (list, tuple)) or len(size) != 2:
                    raise ParameterError("")
                d["size"] = _size(size)
            except ParameterError:
                raise _problem("size", f"must be [width, height] in whole pixels, got {str(d['size'])[:40]!r}") from None
        cam = d.get("camera", {})
        if not isinstance(cam, dict) or set(cam) - _CAMERA_KEYS:
            bad = sorted(set(cam) - _CAMERA_KEYS) if isinstance(cam, dict) else ["(not an object)"]
            raise _problem("camera", f"unknown key {bad[0]!r}")
        for key in ("light", "color", "lighting"):
            if d.get(key) is not None:
                try:
                    d[key] = tuple(float(v) for v in d[key])
                except (TypeError, ValueError):
                    raise _problem(key, f"must be a list of numbers, got {d[key]!r}") from None
        if d.get("crop") is not None:
            d["crop"] = tuple(d["crop"])
        if isinstance(d.get("background"), list):
            d["background"] = tuple(d["background"])
        tf = d.get("transfer_function", {"preset": "auto"})
        if not isinstance(tf, dict) or not ({"preset", "points", "regions"} & set(tf)):
            raise _problem("transfer_function", "give {\"preset\": NAME}, {\"points\": ...} or {\"regions\": ...}")
        d["layers"] = [_layer_entry(i, e, base) for i, e in enumerate(d.get("layers") or [])]
        if d["layers"] and d.get("mode", "mip") != "dvr":
            raise _problem("layers", "are drawn in dvr: set \"mode\": \"dvr\"")
        return cls(**d)

    def layer_objects(self, volume=None, volumes: dict | None = None, base_tf=None) -> list:
        """The scene's :class:`voxray.layers.Layer` list: its own volume first, then ``layers``.
        ``volumes`` (the viewer's: only what a client added) maps each layer's ``volume`` and
        ``labels`` to what was loaded; without it they are read from their files."""
        import voxray
        from voxray.layers import Layer
        from voxray.transfer import TransferFunction

        base = voxray.load(self.volume) if volume is None else volume
        out = [Layer(base, transfer_function=self.transfer_function_object() if base_tf is None else base_tf)]
        for i, e in enumerate(self.layers):
            e = dict(e)
            key, channel, frame = e.pop("volume"), e.pop("channel", None), e.pop("frame", None)
            if volumes is None:
                vol = voxray.load(key, channel=channel, frame=frame)
            elif key in volumes:
                vol = volumes[key]
            else:
                raise _problem(f"layers[{i}].volume", f"{key!r} was not added as a layer")
            if volumes is not None and isinstance(e.get("labels"), str) and e["labels"] != "default":
                if e["labels"] not in volumes:
                    raise _problem(f"layers[{i}].labels", f"{e['labels']!r} was not added as a label table")
                e["labels"] = volumes[e["labels"]]
            if isinstance(e.get("hidden_labels"), list):
                e["hidden_labels"] = tuple(int(v) for v in e["hidden_labels"])
            tf = e.pop("transfer_function", None)
            if isinstance(tf, dict):
                tf = str(tf["preset"]) if "preset" in tf else TransferFunction.from_dict(tf)
            for key in ("window", "threshold"):
                if isinstance(e.get(key), list):
                    e[key] = tuple(e[key])
            out.append(Layer(vol, transfer_function=tf, **e))
        return out

    def camera_object(self):
        """The :class:`voxray.Camera` of this scene."""
        from voxray.camera import Camera

        cam = dict(self.camera)
        for key in ("rotations", "eye", "target", "up"):
            if cam.get(key) is not None:
                cam[key] = tuple(float(v) for v in cam[key])
        try:
            return Camera(**cam)
        except TypeError as e:
            raise _problem("camera", str(e)) from None

    def transfer_function_object(self):
        """The transfer function (an object or a preset name) of this scene."""
        from voxray.transfer import TransferFunction, TransferFunction2D

        tf = self.transfer_function
        if "preset" in tf:
            return str(tf["preset"])
        if "regions" in tf:
            return TransferFunction2D.from_dict(tf)
        return TransferFunction.from_dict(tf)

    def render(self, volume=None, size: tuple[int, int] | int | None = None, volumes: dict | None = None,
               **overrides):
        """Render the scene (``volume`` given saves loading it again; ``size`` overrides).

        Examples
        --------
        >>> from voxray.scene import Scene
        >>> Scene(volume="sample:ball", mode="iso", iso_level=0.5).render(size=16).values.shape
        (16, 16, 4)
        """
        import voxray
        from voxray.options import RENDER_OPTIONS

        vol = voxray.load(self.volume) if volume is None else volume
        colour = self.mode in ("dvr", "iso")
        # Every render option the scene stores, as render's keyword of the same name.
        kw: dict = {o.name: getattr(self, o.name) for o in RENDER_OPTIONS if o.scene and (colour or not o.colour_only)}
        kw["clip_planes"] = [(tuple(p), tuple(n)) for p, n in self.clip_planes]
        if colour:
            kw["transfer_function"] = self.transfer_function_object()
        elif not isinstance(self.background, (int, float)) or isinstance(self.background, bool):
            kw["background"] = 0.0
        kw.update(camera=self.camera_object(), size=self.size if size is None else size)
        kw.update(overrides)
        if self.layers:
            from voxray.layers import render_layers

            keep = {k: kw[k] for k in ("camera", "size", "step", "jitter", "clip_planes", "crop", "early_stop",
                                       "background", "threads", "cancel", "max_samples", "lighting", "light")
                    if k in kw}
            layers = self.layer_objects(vol, volumes, base_tf=kw.get("transfer_function"))
            if self.blend == "color":
                from voxray.layers import color_layers

                layers = color_layers([ly.volume for ly in layers])
            return render_layers(layers, blend=self.blend, **keep)
        return voxray.render(vol, self.mode, **kw)

    def png_args(self) -> dict:
        """Window, level and colormap for writing a projection (nothing for colour modes)."""
        if self.mode in ("dvr", "iso"):
            return {}
        both = self.window is not None and self.level is not None
        return {"window": self.window if both else None, "level": self.level if both else None,
                "colormap": self.colormap}

    def save(self, path: str | os.PathLike) -> Path:
        """Write the scene as JSON, atomically, with the volume's absolute path and its path
        relative to the scene file.

        Examples
        --------
        >>> import os, tempfile
        >>> from voxray.scene import Scene, load_scene
        >>> p = Scene(volume="sample:ball").save(os.path.join(tempfile.mkdtemp(), "s.json"))
        >>> load_scene(p).volume
        'sample:ball'
        """
        from voxray.image import atomic_write

        d = self.to_dict()
        if not self.volume.startswith("sample:") and Path(self.volume).exists():
            volume = Path(self.volume).resolve()
            d["volume"] = str(volume)
            try:
                d = {"voxray_scene": d.pop("voxray_scene"), "volume": d.pop("volume"),
                     "volume_relative": os.path.relpath(volume, Path(path).resolve().parent), **d}
            except ValueError:  # another drive (Windows): the absolute path alone
                pass
        for e in d.get("layers", []):
            for key in ("volume", "labels"):
                value = e.get(key)
                if isinstance(value, str) and value != "default" and not value.startswith("sample:") \
                        and Path(value).exists():
                    e[key] = str(Path(value).resolve())
                    try:
                        e[f"{key}_relative"] = os.path.relpath(e[key], Path(path).resolve().parent)
                    except ValueError:
                        pass
        text = json.dumps(d, indent=1, allow_nan=False)
        return atomic_write(path, lambda f: f.write(text.encode()))

    def with_(self, **changes) -> "Scene":
        """A copy with some fields changed."""
        return replace(self, **changes)


#: What a scene's layer entry may hold (the fields of :class:`voxray.layers.Layer`, files by path).
_LAYER_KEYS = {"volume", "volume_relative", "channel", "frame", "transfer_function", "colormap", "window", "opacity",
               "threshold", "negative_colormap", "ramp", "labels", "labels_relative", "hidden_labels", "surface",
               "visible", "name"}


def _layer_entry(i: int, e, base) -> dict:
    """Layer entry ``i`` of a scene, checked, its files found as the scene's own volume is."""
    if not isinstance(e, dict) or not isinstance(e.get("volume"), str):
        raise _problem(f"layers[{i}]", "each layer is an object with a \"volume\" path")
    unknown = sorted(set(e) - _LAYER_KEYS)
    if unknown:
        raise _problem(f"layers[{i}].{unknown[0]}", f"unknown key (allowed: {', '.join(sorted(_LAYER_KEYS))})")
    e = dict(e)
    for key in ("volume", "labels"):
        rel = e.pop(f"{key}_relative", None)
        value = e.get(key)
        if base is not None and isinstance(value, str) and not value.startswith("sample:") and value != "default":
            e[key] = _volume_path(value, rel, Path(base))
    return e


def _volume_path(volume: str, relative: str | None, base: Path) -> str:
    """The scene's volume file: relative to the scene file's folder first, then as stored
    (absolute, or relative to the scene file in scenes of before ``volume_relative``)."""
    tried = []
    for candidate in ([base / relative] if relative else []) + [Path(volume) if os.path.isabs(volume) else base / volume]:
        if candidate.exists():
            return str(candidate)
        tried.append(str(candidate))
    raise _problem("volume", f"not found: tried {' and '.join(repr(t) for t in dict.fromkeys(tried))}")


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene file; a bad file raises ``ReadError`` naming it and the problem.

    Examples
    --------
    >>> import os, tempfile
    >>> from voxray.scene import load_scene
    >>> p = os.path.join(tempfile.mkdtemp(), "s.json")
    >>> _ = open(p, "w").write('{"volume": "sample:ball", "mdoe": "mip"}')
    >>> load_scene(p)
    Traceback (most recent call last):
    ...
    voxray._errors.ReadError: cannot read '...s.json': invalid parameter `scene.mdoe`: unknown key (allowed: ...)
    """
    try:
        d = json.loads(Path(path).read_text())
    except OSError as e:
        raise ReadError(f"cannot read {str(path)!r}: {e.strerror or e}") from None
    except (ValueError, UnicodeDecodeError) as e:
        raise ReadError(f"cannot read {str(path)!r}: not JSON ({e})") from None
    try:
        return Scene.from_dict(d, base=Path(path).resolve().parent)
    except ParameterError as e:
        raise ReadError(f"cannot read {str(path)!r}: {e}") from None

