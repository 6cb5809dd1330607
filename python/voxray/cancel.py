"""Stopping a render that is running, from another thread."""

from __future__ import annotations

__all__ = ["Cancel"]


class Cancel:
    """A flag a running render checks as it goes: ``cancel()`` it from another thread and the
    render raises :class:`voxray.CancelledError` soon after (within a tile of pixels).

    Examples
    --------
    >>> import threading, voxray
    >>> c = voxray.Cancel()
    >>> c.cancel()
    >>> try:
    ...     voxray.render(voxray.phantoms.ball(16), "mip", size=16, cancel=c)
    ... except voxray.CancelledError as e:
    ...     print(e)
    cancelled
    """

    def __init__(self) -> None:
        from voxray import _core

        self._core = _core.Cancel()

    def cancel(self) -> None:
        """Ask every render given this flag to stop."""
        self._core.cancel()

    @property
    def cancelled(self) -> bool:
        """Whether :meth:`cancel` was called."""
        return bool(self._core.cancelled)
