"""Movie files: MP4 (H.264) and WebM (VP9) through PyAV, GIF through Pillow, a PNG folder.

Every writer takes frames one at a time (nothing but the encoder's own buffers is kept) and
writes under a temporary name beside the output; :meth:`Writer.close` renames it into place,
:meth:`Writer.abort` removes it, so an interrupted movie leaves no partial file under the
final name.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from voxray._errors import ParameterError

__all__ = ["SUFFIXES", "Writer", "BackgroundWriter", "open_writer", "PYAV_MISSING", "even"]

#: What each output suffix writes; a path with no suffix (or ending in a slash) is a PNG folder.
SUFFIXES = {".mp4": "mp4", ".m4v": "mp4", ".webm": "webm", ".gif": "gif"}
#: The one line shown when PyAV is needed but absent.
PYAV_MISSING = "MP4 and WebM need PyAV: pip install 'voxray[movie]' (or write .gif or a PNG folder)"


def kind_of(path: str | os.PathLike) -> str:
    """``"mp4"``, ``"webm"``, ``"gif"`` or ``"png"`` (a folder) for an output path."""
    text = os.fspath(path)
    suffix = Path(text).suffix.lower()
    if text.endswith(("/", os.sep)) or suffix == "":
        return "png"
    if suffix not in SUFFIXES:
        raise ParameterError(f"invalid parameter `output`: {Path(text).name!r} is not a movie; write "
                             f"{', '.join(sorted(SUFFIXES))} or a folder of PNG frames (a path without a suffix)")
    return SUFFIXES[suffix]


def even(rgb: np.ndarray) -> np.ndarray:
    """The frame with a black row and column added where its height or width is odd (the
    4:2:0 chroma of H.264 and VP9 needs even sides)."""
    h, w = rgb.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return rgb
    out = np.zeros((h + h % 2, w + w % 2, 3), np.uint8)
    out[:h, :w] = rgb
    return out


class Writer:
    """Base of the movie writers: a temporary output beside ``path``."""

    def __init__(self, path: Path, fps: float, quality: int) -> None:
        self.path, self.fps, self.quality, self.frames = path, fps, quality, 0
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise ParameterError(f"invalid parameter `output`: folder {str(parent)!r} does not exist")
        self.parent = parent

    def write(self, rgb: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 frame."""
        raise NotImplementedError

    def close(self) -> Path:
        """Finish the file and give it its name."""
        raise NotImplementedError

    def abort(self) -> None:
        """Remove what was written."""
        raise NotImplementedError


class _FileWriter(Writer):
    def __init__(self, path: Path, fps: float, quality: int) -> None:
        super().__init__(path, fps, quality)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=self.parent)
        os.close(fd)
        self.tmp = Path(tmp)

    def _rename(self) -> Path:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self.tmp, 0o666 & ~umask)
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        try:
            self.tmp.unlink()
        except FileNotFoundError:
            pass


class VideoWriter(_FileWriter):
    """H.264 in MP4 or VP9 in WebM, yuv420p, by PyAV (FFmpeg's libraries, shipped in its wheel).
    ``quality`` 0-10 maps to the codec's constant-quality factor (10 best)."""

    def __init__(self, path: Path, fps: float, quality: int, kind: str) -> None:
        try:
            import av
        except ImportError:
            raise ParameterError(f"invalid parameter `output`: {PYAV_MISSING}") from None
        super().__init__(path, fps, quality)
        self.kind = kind
        from fractions import Fraction

        self.container = av.open(str(self.tmp), mode="w", format=kind)
        codec = "libx264" if kind == "mp4" else "libvpx-vp9"
        self.stream = self.container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
        self.stream.pix_fmt = "yuv420p"
        if kind == "mp4":
            self.stream.options = {"crf": str(round(40 - 3 * quality)), "preset": "faster"}
        else:
            self.stream.options = {"crf": str(round(60 - 5 * quality)), "b": "0", "row-mt": "1"}
        self.size: tuple[int, int] | None = None

    def write(self, rgb: np.ndarray) -> None:
        import av

        rgb = even(rgb)
        if self.size is None:
            self.size = (rgb.shape[1], rgb.shape[0])
            self.stream.width, self.stream.height = self.size
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.frames += 1

    def close(self) -> Path:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()
        return self._rename()

    def abort(self) -> None:
        try:
            self.container.close()
        except Exception:  # the container may be half set up; the file goes either way
            pass
        super().abort()


class GifWriter(_FileWriter):
    """A looping GIF with one palette for the whole movie (taken from sample frames, given
    before the first frame), each frame mapped to it without dithering (no shimmer)."""

    def __init__(self, path: Path, fps: float, quality: int) -> None:
        super().__init__(path, fps, quality)
        self.file = open(self.tmp, "wb")
        self.palette = None
        # GIF delays are in hundredths of a second.
        self.duration = max(2, round(100 / fps)) * 10

    def set_palette(self, samples: list[np.ndarray]) -> None:
        """The movie's palette: the greys where every sample is grey, else a median cut of
        the samples side by side."""
        from PIL import Image

        grey = all(np.array_equal(s[..., 0], s[..., 1]) and np.array_equal(s[..., 1], s[..., 2]) for s in samples)
        pal = Image.new("P", (1, 1))
        self.grey = grey
        if grey:
            pal.putpalette(np.repeat(np.arange(256, dtype=np.uint8), 3).tolist())
        else:
            h = max(s.shape[0] for s in samples)
            mosaic = np.concatenate([np.pad(s, ((0, h - s.shape[0]), (0, 0), (0, 0))) for s in samples], axis=1)
            pal = Image.fromarray(mosaic).quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        self.palette = pal

    def write(self, rgb: np.ndarray) -> None:
        from PIL import GifImagePlugin, Image

        if self.palette is None:
            self.set_palette([rgb])
        if self.grey and np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 1], rgb[..., 2]):
            # The grey level is the palette index: exact, and no search.
            q = Image.frombytes("P", (rgb.shape[1], rgb.shape[0]), np.ascontiguousarray(rgb[..., 0]).tobytes())
            q.putpalette(self.palette.getpalette()[:768])
        else:
            q = Image.fromarray(np.ascontiguousarray(rgb)).quantize(palette=self.palette, dither=Image.Dither.NONE)
        if self.frames == 0:
            header, _ = GifImagePlugin.getheader(q, palette=self.palette.getpalette()[:768],
                                                 info={"loop": 0, "duration": self.duration})
            self.file.write(b"".join(header))
        self.file.write(b"".join(GifImagePlugin.getdata(q, duration=self.duration, disposal=1)))
        self.frames += 1

    def close(self) -> Path:
        self.file.write(b";")
        self.file.close()
        return self._rename()

    def abort(self) -> None:
        self.file.close()
        super().abort()


class PngFolderWriter(Writer):
    """``frame_00000.png``, ... in a folder that takes its name when the last frame is in."""

    def __init__(self, path: Path, fps: float, quality: int) -> None:
        path = Path(os.fspath(path).rstrip("/" + os.sep) or ".")
        super().__init__(path, fps, quality)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise ParameterError(f"invalid parameter `output`: {str(path)!r} exists and is not an empty folder")
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".part", dir=self.parent))

    def write(self, rgb: np.ndarray) -> None:
        from PIL import Image

        Image.fromarray(np.ascontiguousarray(rgb)).save(self.tmp / f"frame_{self.frames:05d}.png")
        self.frames += 1

    def close(self) -> Path:
        os.chmod(self.tmp, 0o777 & ~_umask())
        if self.path.is_dir():
            self.path.rmdir()  # empty (checked when opened)
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


class BackgroundWriter:
    """A writer fed from another thread: the encoder works on frame ``k`` while the renderer
    makes frame ``k + 1`` (both release the GIL). At most ``depth`` frames wait in between; an
    encoder error comes back at the next :meth:`write` or at :meth:`close`."""

    def __init__(self, writer: Writer, depth: int = 3) -> None:
        import queue
        import threading

        self.writer, self.error = writer, None
        self.queue: queue.Queue = queue.Queue(maxsize=depth)
        self.thread = threading.Thread(target=self._run, name="voxray-encoder", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            rgb = self.queue.get()
            if rgb is None:
                return
            if self.error is None:
                try:
                    self.writer.write(rgb)
                except BaseException as e:  # handed to the caller's thread
                    self.error = e

    def _check(self) -> None:
        if self.error is not None:
            raise self.error

    def write(self, rgb: np.ndarray) -> None:
        self._check()
        self.queue.put(rgb)

    def set_palette(self, samples) -> None:
        self.writer.set_palette(samples)  # before the first frame, so no race with the thread

    def _finish(self) -> None:
        self.queue.put(None)
        self.thread.join()

    def close(self) -> Path:
        self._finish()
        self._check()
        return self.writer.close()

    def abort(self) -> None:
        # Drop what waits, then stop the thread and remove the file.
        try:
            while True:
                self.queue.get_nowait()
        except Exception:
            pass
        self.error = self.error or RuntimeError("aborted")
        self._finish()
        self.writer.abort()


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def open_writer(path: str | os.PathLike, fps: float = 24.0, quality: int = 8) -> Writer:
    """The writer for ``path``'s suffix.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from voxray.animation.encode import open_writer
    >>> w = open_writer(os.path.join(tempfile.mkdtemp(), "spin.gif"), fps=10)
    >>> for k in range(3):
    ...     w.write(np.full((8, 8, 3), 80 * k, np.uint8))
    >>> w.close().name
    'spin.gif'
    """
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `fps`: must be a number, got {fps!r}") from None
    if not (0 < fps <= 240):
        raise ParameterError(f"invalid parameter `fps`: must be in (0, 240], got {fps}")
    if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)) or not 0 <= quality <= 10:
        raise ParameterError(f"invalid parameter `quality`: must be a whole number 0 to 10, got {quality!r}")
    kind = kind_of(path)
    p = Path(path)
    if kind in ("mp4", "webm"):
        return VideoWriter(p, fps, int(quality), kind)
    if kind == "gif":
        return GifWriter(p, fps, int(quality))
    return PngFolderWriter(p, fps, int(quality))
