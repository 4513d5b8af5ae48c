"""The check that a ``last.pt`` resume state is a state of this run (:func:`logogeo.training.fit`): the same
seed, data digest and config signature; a :class:`~logogeo.config.ConfigError` naming what differs otherwise.

No torch here: the state comes in as the dict ``torch.load`` read.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["check_resume"]


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def check_resume(saved: dict[str, Any], last_pt: Path, seed: int, signature: dict[str, Any] | None,
                 data_digest: str | None) -> None:
    """ConfigError unless ``last.pt`` is a state of this run: same seed, data digest and config signature."""
    from logogeo.config import ConfigError

    where = f"{last_pt} (resume state of --out {last_pt.parent})"
    if "seed" in saved and int(saved["seed"]) != int(seed):
        raise ConfigError(f"{where} was trained with seed {int(saved['seed'])}, this run has seed {seed}: "
                          "choose another --out (or --no-resume to start over)")
    if data_digest is not None and saved.get("data_digest") != data_digest:
        have = saved.get("data_digest")
        raise ConfigError(f"{where} was trained on other data (digest {have or 'not recorded'}, this data "
                          f"{data_digest}): point --data at the run's cache (copy it along with --out), or choose "
                          "another --out (or --no-resume to start over)")
    if signature is not None:
        have_sig = json.loads(saved["signature"]) if saved.get("signature") else None
        want = json.loads(json.dumps(signature, sort_keys=True, default=str))
        if have_sig != want:
            if have_sig is None:
                raise ConfigError(f"{where} records no config (written by an older version): choose another --out "
                                  "(or --no-resume to start over)")
            a, b = _flat(have_sig), _flat(want)
            diff = sorted(k for k in set(a) | set(b) if a.get(k, "<absent>") != b.get(k, "<absent>"))
            shown = ", ".join(f"{k}: {a.get(k, '<absent>')!r} -> {b.get(k, '<absent>')!r}" for k in diff[:8])
            raise ConfigError(f"{where} is a run of another config ({shown}{', ...' if len(diff) > 8 else ''}): "
                              "resume with the run's options, or choose another --out (or --no-resume)")
