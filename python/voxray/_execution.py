"""How the core runs: worker threads, vector kernels, fast paths and thread pinning.

None of these change a picture beyond float rounding (and most not at all); they exist to
compare both sides of a fast path in one process, and for hosts that share a machine. This
module is the one place where the Python package reads the environment for them, once per
process, at the first call that needs them:

- ``VOXRAY_THREADS``: worker threads (default: all cores);
- ``VOXRAY_SIMD=0``: the portable kernels only (what a CPU without AVX2 runs);
- ``VOXRAY_PADDED=0``: DVR without the edge-padded copy of the volume;
- ``VOXRAY_OBJECT_ORDER=0``: every ray walks the volume's blocks (no footprints);
- ``VOXRAY_PIN_THREADS=1``: bind each worker thread to one CPU.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, replace

import numpy as np

from voxray._errors import ParameterError

__all__ = ["Execution", "KERNELS", "TRAVERSALS", "default_execution", "execution_args"]

#: Allowed values of ``Execution.kernels``.
KERNELS = ("auto", "avx2", "portable")
#: Allowed values of ``Execution.traversal``.
TRAVERSALS = ("auto", "walk", "footprints")


@dataclass(frozen=True)
class Execution:
    """Execution options of renders, meshes and slices.

    Parameters
    ----------
    threads : int, optional
        Worker threads (default: all cores).
    kernels : {"auto", "avx2", "portable"}
        The widest vector kernels allowed (each only where the CPU has it).
    padded : bool
        DVR of a volume reads an edge-padded copy of it (no clamped kernels at its faces).
    traversal : {"auto", "walk", "footprints"}
        How renders go through the volume's blocks: the render plan's choice, every ray in
        ray order, or brick footprints where the mode has them.
    pin : bool
        Bind each worker thread of a pool to one CPU.

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray import Execution
    >>> vol = voxray.phantoms.ball(16)
    >>> fast = voxray.render(vol, "mip", size=16)
    >>> plain = voxray.render(vol, "mip", size=16, execution=Execution(kernels="portable", traversal="walk"))
    >>> bool(np.array_equal(fast.values, plain.values))
    True
    """

    threads: int | None = None
    kernels: str = "auto"
    padded: bool = True
    traversal: str = "auto"
    pin: bool = False

    def __post_init__(self) -> None:
        if self.threads is not None:
            _check_threads(self.threads, "threads")
        if self.kernels not in KERNELS:
            raise ParameterError(f"invalid parameter `kernels`: must be one of {', '.join(KERNELS)}, "
                                 f"got {self.kernels!r}")
        if self.traversal not in TRAVERSALS:
            raise ParameterError(f"invalid parameter `traversal`: must be one of {', '.join(TRAVERSALS)}, "
                                 f"got {self.traversal!r}")

    def _core(self) -> dict:
        return {"threads": self.threads, "kernels": self.kernels, "padded": bool(self.padded),
                "traversal": self.traversal, "pin": bool(self.pin)}


def _check_threads(threads, name: str) -> int:
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= 1024:
        raise ParameterError(f"invalid parameter `{name}`: must be an integer from 1 to 1024, got {threads!r}")
    return int(threads)


@functools.lru_cache(maxsize=1)
def default_execution() -> Execution:
    """The options the environment asks for (read once per process; see the module docs).

    Examples
    --------
    >>> from voxray._execution import default_execution
    >>> default_execution().kernels in ("auto", "portable")
    True
    """
    env = os.environ
    threads = env.get("VOXRAY_THREADS", "").strip()
    if threads:
        try:
            n = int(threads)
        except ValueError:
            raise ParameterError(f"invalid parameter `VOXRAY_THREADS`: must be an integer, got {threads!r}") from None
        threads_n: int | None = _check_threads(n, "VOXRAY_THREADS")
    else:
        threads_n = None
    off = lambda name: env.get(name, "").strip() == "0"  # noqa: E731
    on = lambda name: env.get(name, "").strip() in ("1", "yes", "true")  # noqa: E731
    return Execution(threads=threads_n, kernels="portable" if off("VOXRAY_SIMD") else "auto",
                     padded=not off("VOXRAY_PADDED"), traversal="walk" if off("VOXRAY_OBJECT_ORDER") else "auto",
                     pin=on("VOXRAY_PIN_THREADS"))


def execution_args(threads: int | None = None, execution: Execution | None = None) -> dict:
    """The core's execution dict: ``execution`` (default: the environment's), with ``threads``
    when given.

    Examples
    --------
    >>> from voxray._execution import execution_args
    >>> execution_args(2)["threads"]
    2
    """
    if execution is None:
        execution = default_execution()
    elif not isinstance(execution, Execution):
        raise ParameterError(f"invalid parameter `execution`: must be a voxray.Execution, got "
                             f"{type(execution).__name__}")
    if threads is not None:
        execution = replace(execution, threads=_check_threads(threads, "threads"))
    return execution._core()
