"""The options of a render, one name per concept, from which the keyword of
:func:`voxray.render`, the key of a scene file and the flag of ``voxray render`` follow.

Each :class:`Option` is the keyword itself (``iso_level``), the scene key (the same name) and
the CLI flag (the name with dashes, ``--iso-level``), with its default, its help and how the
CLI and a scene file spell a value. The CLI adds its flags from this list and the scene reads
and writes its keys from it; a test checks that each side has every option and nothing
else.

Old names keep working for one release with a ``DeprecationWarning``: ``render(level=)``
(now ``iso_level``), ``voxray render --mode iso --level`` and ``voxray mesh --level`` (now
``--iso-level``), and the four lighting keywords of :func:`voxray.render_mesh` (now
``lighting``).

Examples
--------
>>> from voxray.options import RENDER_OPTIONS, option
>>> option("iso_level").flag
'--iso-level'
>>> [o.name for o in RENDER_OPTIONS if o.colour_only][:3]
['transfer_function', 'shade', 'light']
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["Option", "RENDER_OPTIONS", "option", "deprecated", "parse_floats"]


def parse_floats(n: int) -> Callable[[str], tuple[float, ...]]:
    """A CLI parser for ``n`` comma-separated numbers."""

    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise ValueError(f"must be {n} comma-separated numbers, got {text!r}") from None
        if len(vals) != n:
            raise ValueError(f"must be {n} comma-separated numbers, got {text!r}")
        return vals

    return parse


@dataclass(frozen=True)
class Option:
    """One render option.

    Parameters
    ----------
    name : str
        The keyword of :func:`voxray.render` and the key of a scene file.
    default : object
        The default value.
    help : str
        What it does (the CLI's help).
    colour_only : bool
        Only DVR and iso take it.
    cli : {"auto", "custom", None}
        ``voxray render``'s flag for it (``flag``): made from this entry, written by hand
        where its text needs more (``--depth FILE`` also names the file, ``--background``
        takes a grey, R,G,B or none), or none.
    scene : bool
        Scene files store it.
    parse : callable, optional
        How the CLI turns the flag's text into the value (default: ``float`` for numbers,
        a switch for booleans).
    metavar : str, optional
        The CLI's placeholder.
    repeat : bool
        The CLI flag is given once per item (``--clip-plane`` for ``clip_planes``).
    """

    name: str
    default: Any
    help: str
    colour_only: bool = False
    cli: str | None = "auto"
    scene: bool = True
    parse: Callable[[str], Any] | None = None
    metavar: str | None = None
    repeat: bool = False

    @property
    def flag(self) -> str:
        """The CLI flag: the name with dashes (the singular for a repeated flag)."""
        base = self.name[:-1] if self.repeat and self.name.endswith("s") else self.name
        return "--" + base.replace("_", "-")


#: Every option of :func:`voxray.render` but the volume, the mode, the camera and the size.
RENDER_OPTIONS: tuple[Option, ...] = (
    Option("step", None, "sample distance in world units (default: half the smallest spacing)", parse=float),
    Option("interpolation", "trilinear", "nearest or trilinear (default trilinear)", parse=str),
    Option("jitter", None, "seed of a per-pixel jitter of sample positions, against wood-grain rings",
           parse=int, metavar="SEED"),
    Option("skipping", True, "skip empty blocks and stop rays early (the picture is the same)", cli=None),
    Option("depth", False, "mip, minip: also compute the depth of the extreme", cli="custom", scene=False),
    Option("background", 0.0, "projections: the value where rays miss; dvr, iso: grey, R,G,B or none",
           cli="custom"),
    Option("clip_planes", (), "keep the side of the plane through P that N points to (world; up to 6)",
           parse=parse_floats(6), metavar="PX,PY,PZ,NX,NY,NZ", repeat=True),
    Option("crop", None, "keep only the world box X0,X1,Y0,Y1,Z0,Z1", parse=parse_floats(6),
           metavar="X0,X1,Y0,Y1,Z0,Z1"),
    Option("transfer_function", None, "dvr: the transfer function (CLI: --tf FILE or --preset NAME)",
           colour_only=True, cli=None),
    Option("shade", False, "dvr: shade by the gradient (iso is always shaded)", colour_only=True),
    Option("light", None, "world direction toward the light (default: a headlight)", colour_only=True,
           parse=parse_floats(3), metavar="X,Y,Z"),
    Option("lighting", (0.2, 0.7, 0.3, 40.0), "Blinn-Phong ambient, diffuse, specular, shininess",
           colour_only=True, parse=parse_floats(4), metavar="A,D,S,N"),
    Option("preintegrate", False, "dvr: pre-integrated transfer function lookup", colour_only=True),
    Option("iso_level", None, "iso: the level (default: the middle of the value range)", colour_only=True,
           parse=float),
    Option("color", (0.9, 0.85, 0.75), "iso: surface colour", colour_only=True, parse=parse_floats(3),
           metavar="R,G,B"),
    Option("early_stop", 0.99, "dvr: stop rays at this opacity", colour_only=True, parse=float),
    Option("box", False, "dvr, iso: draw the bounding box and axes", colour_only=True),
    Option("threads", None, "worker threads (default $VOXRAY_THREADS or all cores)", scene=False, parse=int),
    Option("max_samples", 2.0e11, "refuse a render that would take more samples (pixels times the samples "
           "of a ray through the volume's diagonal)", scene=False, parse=float),
)

_BY_NAME = {o.name: o for o in RENDER_OPTIONS}


def option(name: str) -> Option:
    """The option called ``name``."""
    return _BY_NAME[name]


def deprecated(old: str, new: str, where: str = "parameter") -> None:
    """Warn that ``old`` is an old name for ``new`` (kept for one release)."""
    warnings.warn(f"the {where} {old!r} is deprecated: use {new!r} (the old name goes in the next release)",
                  DeprecationWarning, stacklevel=3)
