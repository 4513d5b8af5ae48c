"""Per-scene parts of a long data build, so that a stopped build goes on at the next scene.

The training-data builders (the implicit localizer's cache, the planners' samples) render many scenes, each
from its own seeds, and write their arrays once at the end. :class:`SceneParts` keeps each finished scene's
output (its record and the lists it appended) in a folder until then: a build that is stopped (a session
ends, a machine is shut down) reads the finished scenes back and renders only the rest, and since the scenes
are independent the arrays are the same as those of a build in one sitting. A part is used only under the
same ``key`` (the data config, the data format and whatever else changes the samples); a part of another key
is rendered again.
"""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path
from typing import Any

from logogeo.atomic import atomic_write

__all__ = ["SceneParts", "group_lengths"]

Stores = dict[str, dict[str, list[Any]]]
"""Named groups of lists that a scene appends to (e.g. ``{"D": {"bev": [...], ...}}``)."""


class SceneParts:
    """Each finished scene's output, one pickle per scene ``(split, index)`` in ``folder``.

    Args:
        folder: where the parts are kept (created on the first save).
        key: what the samples depend on; a part saved under another key is ignored (and overwritten).
    """

    def __init__(self, folder: str | Path, key: dict[str, Any]) -> None:
        self.folder = Path(folder)
        self.key = json.dumps(key, sort_keys=True, default=str)

    def _path(self, split: int, index: int) -> Path:
        return self.folder / f"{split}_{index}.pkl"

    def load(self, split: int, index: int, stores: Stores) -> tuple[bool, Any]:
        """Append scene ``(split, index)``'s kept lists to ``stores``; returns ``(found, record)``
        (``(False, None)`` where no part of this key is kept)."""
        path = self._path(split, index)
        if not path.exists():
            return False, None
        with path.open("rb") as f:
            part = pickle.load(f)
        if part.get("key") != self.key:
            return False, None
        for name, store in stores.items():
            for k, v in part["stores"][name].items():
                store[k].extend(v)
        return True, part["record"]

    def save(self, split: int, index: int, record: Any, stores: Stores, start: dict[str, int]) -> None:
        """Keep scene ``(split, index)``: its ``record`` and what it appended to each group of ``stores`` after
        ``start[group]`` (the group's list lengths before the scene), written atomically."""
        self.folder.mkdir(parents=True, exist_ok=True)
        kept = {name: {k: v[start[name]:] for k, v in store.items()} for name, store in stores.items()}
        atomic_write(self._path(split, index), pickle.dumps({"key": self.key, "record": record, "stores": kept}))

    def clear(self) -> None:
        """Drop the parts (the build's arrays are written)."""
        shutil.rmtree(self.folder, ignore_errors=True)


def group_lengths(stores: Stores) -> dict[str, int]:
    """Each group's list length (its lists grow together): the ``start`` of :meth:`SceneParts.save`."""
    return {name: len(next(iter(store.values()))) if store else 0 for name, store in stores.items()}
