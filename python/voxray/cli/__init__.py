"""The ``voxray`` command: render, info, demo.

Every failure prints one line ``voxray: error: ...`` and exits with status 2 (bad usage or
input) or 1 (anything else); ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import sys
from typing import Sequence

from ._args import _UsageError
from ._parser import _parser

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``voxray`` command line; returns the exit status.

    Examples
    --------
    >>> from voxray.cli import main
    >>> main(["info", "sample:ball"])  # doctest: +ELLIPSIS
    input:       sample:ball
    ...
    0
    """
    import warnings

    parser = _parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        # One line per warning of voxray's own (old names), nothing of the libraries' (their
        # notes about a damaged file would come before the one error line that says it).
        formatted = warnings.formatwarning
        if not args.debug:
            import logging

            # nibabel and pydicom report what they fix in a file through their loggers.
            for name in ("nibabel", "pydicom", "tifffile", "zarr", "numcodecs"):
                logging.getLogger(name).setLevel(logging.CRITICAL)
            warnings.simplefilter("ignore")
            warnings.filterwarnings("default", category=DeprecationWarning, module=r"(voxray(\.|$)|__main__)")
            warnings.formatwarning = lambda message, *_a, **_k: f"voxray: warning: {message}\n"
        try:
            return _run(args)
        finally:
            warnings.formatwarning = formatted


def _run(args) -> int:
    try:
        return args.func(args)
    except BrokenPipeError:  # `voxray info ... | head`
        return 0
    except KeyboardInterrupt:
        sys.stderr.write("voxray: error: interrupted\n")
        return 130
    except Exception as e:  # one line for the user; the traceback only with --debug
        if args.debug:
            raise
        from voxray._errors import VoxrayError

        code = 2 if isinstance(e, (VoxrayError, ValueError, _UsageError, OSError)) else 1
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        sys.stderr.write(f"voxray: error: {msg}\n")
        return code
