"""The readers' error type (private): :class:`SequenceError`, below :mod:`logogeo.io.frames` and the image
files (:mod:`logogeo.io._images`) that both raise it. Importable from :mod:`logogeo.io` and
:mod:`logogeo.io.frames`, where it was first defined."""

from __future__ import annotations

__all__ = ["SequenceError"]


class SequenceError(ValueError):
    """A sequence folder, or a file in it, is malformed or of an unrecognised layout."""
