"""The viewer inside Jupyter: :func:`show` returns a widget (anywidget: JupyterLab, Notebook 7,
VS Code) that speaks the render protocol of ``voxray view``. The kernel renders every frame and
the browser only shows them, so it works on a remote machine without a GPU.

Each widget holds its own volume, scene and pick; two widgets in one notebook share nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from voxray._errors import ParameterError

__all__ = ["show", "ANYWIDGET_MISSING"]

#: The one line shown when the widget is asked for but anywidget is absent.
ANYWIDGET_MISSING = "the notebook widget needs anywidget: pip install 'voxray[notebook]'"

_STATIC = Path(__file__).parent / "viewer" / "static"


def _client_scene(scene, volume) -> dict:
    """The scene as the widget's page keeps it: a look-at camera (eye, target, up) that renders
    as the scene's own camera does, whatever form that took."""
    from voxray import _core

    cam = scene.camera_object().framing(volume.box_corners())
    w, h = scene.size
    d = _core.resolve_camera(volume.box_corners(), cam._core_args(w, h))
    forward = np.asarray(d["forward"], float)
    target = np.asarray(cam.target if cam.target is not None else np.mean(volume.box_corners(), axis=0), float)
    eye = np.asarray(cam.eye, float) if cam.eye is not None else np.asarray(d["eye"], float)
    camera = {"eye": [float(v) for v in eye], "target": [float(v) for v in target],
              "up": [float(v) for v in d["up"]], "zoom": cam.zoom, "projection": cam.projection, "fov": cam.fov}
    if cam.view_width is not None:
        camera["view_width"] = cam.view_width
    out = scene.to_dict()
    for key in ("voxray_scene", "volume"):
        out.pop(key, None)
    out["camera"] = camera
    out["size"] = [int(v) for v in scene.size]
    # JSON for the page: tuples as lists, no NaN.
    import json

    return json.loads(json.dumps(out, allow_nan=False))


def _widget_class():
    try:
        import anywidget
        import traitlets
    except ImportError:
        raise ParameterError(f"invalid parameter `show`: {ANYWIDGET_MISSING}") from None

    class VolumeWidget(anywidget.AnyWidget):
        """A volume in the notebook: drag to turn, wheel to zoom, click to pick, the mode and
        preset menus, three slice panels (wheel to page). ``scene`` reads and sets what it
        shows; ``picked`` is the last picked point; ``save(path)`` writes the picture."""

        _esm = _STATIC / "widget.js"
        _css = _STATIC / "widget.css"
        _info = traitlets.Dict().tag(sync=True)
        _scene = traitlets.Dict().tag(sync=True)
        #: The last pick: ``{"world": [x, y, z], "voxel": [z, y, x]}`` (None where nothing was hit).
        picked = traitlets.Dict(allow_none=True, default_value=None).tag(sync=True)

        def __init__(self, loaded, scene, threads=None) -> None:
            self._loaded, self._source, self._threads = loaded, scene.volume, threads
            super().__init__(_info=loaded.info, _scene=_client_scene(scene, loaded.volume))
            self.on_msg(self._answer)

        def _answer(self, _widget, msg, _buffers) -> None:
            from voxray.viewer.frames import handle

            if not isinstance(msg, dict):
                return
            try:
                meta, data = handle(self._loaded, msg, self._threads)
            except Exception as e:  # every request gets its answer; the widget lives on
                text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                self.send({"type": "error", "id": msg.get("id"), "message": text[:300]})
                return
            if meta.get("type") == "pick":
                self.picked = {"world": meta["world"], "voxel": meta["voxel"]}
            self.send(meta, buffers=None if data is None else [data])

        @property
        def scene(self):
            """The scene shown (a :class:`voxray.scene.Scene`); set one, or a dict of its
            fields, to change the view."""
            from voxray.scene import Scene

            d = dict(self._scene)
            d["volume"] = self._source
            return Scene.from_dict(d)

        @scene.setter
        def scene(self, value) -> None:
            from voxray.scene import Scene

            if isinstance(value, dict):
                value = Scene.from_dict({**value, "volume": self._source})
            if not isinstance(value, Scene):
                raise ParameterError(f"invalid parameter `scene`: must be a Scene or a dict, got {type(value).__name__}")
            self._scene = _client_scene(value, self._loaded.volume)

        def render(self):
            """The picture shown, at full quality (a :class:`voxray.Image`)."""
            return self.scene.render(volume=self._loaded.volume, threads=self._threads)

        def save(self, path: str | os.PathLike) -> Path:
            """Write the picture shown, at full quality, as the scene's PNG (or .npy, .tif)."""
            scene = self.scene
            return self.render().save(path, **scene.png_args())

    return VolumeWidget


def show(source, mode: str | None = None, size: int | tuple[int, int] = 400, threads: int | None = None,
         **scene_fields):
    """The viewer as a notebook widget.

    Parameters
    ----------
    source : Volume, Scene, str or path
        A volume, a scene (or scene file, ``.json``), or a volume file / ``sample:NAME``.
    mode : str, optional
        The render mode (default: the scene's, or ``mip``).
    size : int or (width, height)
        The 3D view's size in pixels.
    threads : int, optional
        Worker threads per frame.
    **scene_fields
        Other fields of :class:`voxray.scene.Scene` (``camera``, ``transfer_function``, ...).

    Returns
    -------
    VolumeWidget
        Display it (the last expression of a cell); ``widget.scene`` reads and sets the view,
        ``widget.picked`` holds the last click's world point, ``widget.save(path)`` writes the
        picture.

    Examples
    --------
    >>> import voxray
    >>> w = voxray.show("sample:orientation", mode="dvr", size=128)  # doctest: +SKIP
    >>> w.scene = w.scene.with_(camera={"azimuth": 90})  # doctest: +SKIP
    """
    from voxray.render import _size
    from voxray.scene import Scene, load_scene
    from voxray.viewer.frames import describe, load
    from voxray.volume import Volume

    cls = _widget_class()
    w, h = _size(size)
    if isinstance(source, (str, os.PathLike)) and os.fspath(source).lower().endswith(".json"):
        source = load_scene(source)
    if isinstance(source, Scene):
        scene = source
        loaded = load(scene.volume, scene.volume)
    elif isinstance(source, Volume):
        name = getattr(source, "path", None) or "(in memory)"
        loaded = describe(str(name), source)
        scene = Scene(volume=str(name))
    elif isinstance(source, (str, os.PathLike)):
        loaded = load(os.fspath(source), os.fspath(source))
        # Medical files open in the anterior view, as in `voxray view`.
        scene = Scene(volume=os.fspath(source), camera={"view": "anterior"} if loaded.medical else {})
    else:
        raise ParameterError(f"invalid parameter `source`: must be a Volume, a Scene or a path, got "
                             f"{type(source).__name__}")
    changes = dict(scene_fields, size=(w, h))
    if mode is not None:
        changes["mode"] = mode
    try:
        scene = scene.with_(**changes)
    except TypeError as e:
        raise ParameterError(f"invalid parameter `scene`: {e}") from None
    return cls(loaded, scene, threads=threads)
