"""The interactive viewer: ``voxray view [INPUT]`` serves a page that renders with the core.

See :func:`voxray.viewer.server.serve` and ``docs/viewer.md``. Nothing here runs at import.
"""
