"""DAgger for logoplanner: its own closed-loop states on the training scenes, labelled by the expert.

One round (:func:`collect`; ``logogeo train dagger``): ``episodes`` closed-loop episodes of a logoplanner
checkpoint on the ``train`` split (scene ``j`` of family ``("home", "commercial")[j % 2]``: the planners'
training scenes, :func:`eval.episodes.split_scene_seed`), through the default sensor and the benchmark's stop
rule. Every ``label_every``-th step the planner's own inputs (its backbone's pose features, its geometry
memory moved by its own odometry, the goal as its odometry places it: ``LoGoPlanner.last_inputs``) become
a sample whose target is the expert's plan from the **true** pose to the goal
(:func:`logogeo.sim.plan_path` on the scene's navigation grid, time-parameterised from the true heading),
with rotated negatives and clearance labels from the true occupancy
(:func:`planners.train_data.expert_candidates`). The expert never drives: the robot goes where the policy
takes it (Ross et al. 2011, beta = 0), so the samples are the states the policy visits.

The round is a data folder in the training data's format (``geometry.npz`` without the diffusion planner's
inputs, ``backbone.npz``), given to stage 2 with ``--dagger``; ``rows.json`` keeps each episode's outcome
(the round's closed-loop success on the training scenes).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from logogeo.atomic import atomic_write
from logogeo.lie.matrix import xytheta_act_inverse

__all__ = ["collect", "command"]


def _expert_sample(ep: Any, nav: Any, raw: Any, pose: np.ndarray, head: Any, negatives: int,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The expert's candidates from the true world pose ``pose`` to the episode's goal (None: no path)."""
    from logogeo.sim import plan_path
    from logogeo.sim.planning import time_parameterize
    from planners.train_data import expert_candidates

    pp = plan_path(nav, pose[:2], np.asarray(ep.goal, float))
    if pp is None or len(pp.xy) < 2:
        return None
    target = time_parameterize(pp.xy, heading0=float(pose[2])).poses
    return expert_candidates(head, negatives, rng, raw, pose, target)


def collect(out: str | Path, episodes: int = 200, round_index: int = 1, checkpoint: str | None = None,
            label_every: int = 4, progress: bool = True, echo: Any = print, settings: Any = None,
            first: int = 0) -> dict[str, Any]:
    """One DAgger round into ``out`` (see the module docstring); returns its summary (also ``summary.json``).
    ``settings``: the closed loop's :class:`~eval.nav_settings.NavSettings` (default: the benchmark's);
    ``first``: the first training scene (a round split over processes: scenes ``first .. first + episodes - 1``
    each, into their own folders, all given to ``--dagger``)."""
    from eval.closed_loop import EpisodeRunner
    from eval.episodes import NO_LOCALIZER, TRAIN_SPLIT, EpisodeSpec, NavJob
    from eval.nav_settings import NavSettings
    from logogeo.sim import navigation_grid
    from planners.train_config import DataConfig
    from planners.train_data import scene_family

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = DataConfig()
    configs = {"logoplanner": {"checkpoint": checkpoint}} if checkpoint else {}
    runner = EpisodeRunner(["logoplanner"], settings or NavSettings(), configs)
    D: dict[str, list[Any]] = {k: [] for k in ("goal", "actions", "cands", "labels", "split", "scene", "family",
                                               "pose_world")}
    B: dict[str, list[Any]] = {k: [] for k in ("pose_features", "point_features", "patch_points", "goal_own",
                                               "travelled")}
    rows, t0 = [], time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=episodes, desc=f"dagger round {round_index}", unit="episode")
    for j in range(first, first + episodes):
        spec = EpisodeSpec(scene_family(j), j, round_index, split=TRAIN_SPLIT)
        rng = np.random.default_rng([cfg.seed, j, round_index, 17])
        row = _episode(runner, NavJob("logoplanner", NO_LOCALIZER, spec), cfg, rng, label_every, D, B, navigation_grid)
        rows.append(row)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(samples=len(D["split"]), sr=f"{np.mean([r['outcome'] == 'success' for r in rows]):.2f}")
    runner.close()
    if bar is not None:
        bar.close()
    return _write(out, D, B, rows, round_index, checkpoint, time.perf_counter() - t0, echo)


def _episode(runner: Any, job: Any, cfg: Any, rng: np.random.Generator, label_every: int,
             D: dict[str, list[Any]], B: dict[str, list[Any]], navigation_grid: Any) -> dict[str, Any]:
    """Run one episode under the policy, labelling every ``label_every``-th visited state."""
    e = runner.start(job)
    from planners.train_data import true_occupancy

    nav, raw = navigation_grid(e.scene), true_occupancy(e.scene)
    travelled = 0.0
    while not e.done:
        frame, est = e.sense()
        plan = e.planner.plan(frame, est)
        pose = np.asarray(e.trace.poses[-1], float)
        inp = getattr(e.planner, "last_inputs", None)
        if e.k % label_every == 0 and inp is not None:
            got = _expert_sample(e.ep, nav, raw, pose, cfg.head, cfg.negatives, rng)
            if got is not None:
                acts, cands, labels = got
                D["goal"].append(np.asarray(xytheta_act_inverse(pose, np.asarray(e.ep.goal, float)), np.float32))
                D["actions"].append(acts.astype(np.float32))
                D["cands"].append(cands.astype(np.float32))
                D["labels"].append(labels.astype(np.float32))
                D["split"].append(0)
                D["scene"].append(job.episode.scene)
                D["family"].append(job.episode.scene % 2)
                D["pose_world"].append(pose.copy())
                for k in ("pose_features", "point_features", "patch_points"):
                    B[k].append(inp[k].detach().cpu().numpy().astype(np.float16))
                B["goal_own"].append(np.asarray(inp["goal"], np.float32))
                B["travelled"].append(np.float32(travelled))
        e.act(plan, est)
        travelled += float(np.hypot(*(np.asarray(e.trace.poses[-1])[:2] - pose[:2])))
    row = e.row()
    return {k: row.get(k) for k in ("family", "scene", "pair", "outcome", "steps", "ne_m")}


def _write(out: Path, D: dict[str, list[Any]], B: dict[str, list[Any]], rows: list[dict[str, Any]],
           round_index: int, checkpoint: str | None, seconds: float, echo: Any) -> dict[str, Any]:
    """The round's arrays (atomically), its episode rows and its summary."""
    from planners.train_data import file_hash, save_npz

    if not D["split"]:
        raise RuntimeError("the DAgger round labelled no state (every expert plan failed)")
    arrays = {k: np.asarray(v) if k in ("split", "scene", "family") else np.stack(v) for k, v in D.items()}
    save_npz(out, "geometry", arrays)
    save_npz(out, "backbone", {**{k: np.stack(v) for k, v in B.items()}, "split": arrays["split"]})
    sr = float(np.mean([r["outcome"] == "success" for r in rows]))
    summary = {"round": round_index, "episodes": len(rows), "scenes": [rows[0]["scene"], rows[-1]["scene"]],
               "samples": int(len(arrays["split"])),
               "train_sr": sr, "seconds": seconds, "checkpoint": checkpoint or "shipped",
               "checkpoint_sha": file_hash(Path(checkpoint)) if checkpoint else None}
    atomic_write(out / "rows.json", json.dumps(rows, indent=1, default=str))
    atomic_write(out / "summary.json", json.dumps(summary, indent=1))
    echo(f"dagger round {round_index}: {len(rows)} episodes, {summary['samples']} samples, SR on the training "
         f"scenes {100 * sr:.1f} %, {seconds:.0f} s -> {out}")
    return summary


def command(
    out: Path = typer.Option(..., "--out", "-o", help="The round's folder (geometry.npz, backbone.npz, rows.json, "
                             "summary.json), given to stage 2 with --dagger."),
    episodes: int = typer.Option(200, help="Closed-loop episodes on the training scenes (scene j: episode j)."),
    round_index: int = typer.Option(1, "--round", help="The round (the episodes' pair index: each round new ones)."),
    checkpoint: str = typer.Option("", help="The logoplanner checkpoint that drives (default: the shipped one)."),
    label_every: int = typer.Option(4, help="Label every N-th visited state."),
    first: int = typer.Option(0, help="The first training scene (split a round over processes: e.g. --first 0 "
                              "and --first 100 with --episodes 100 each, into two folders)."),
) -> None:
    """One DAgger round of logoplanner (eval.dagger): its own closed-loop states on the training scenes,
    labelled by the expert from the true pose; then `logogeo train planner --variant logoplanner --dagger OUT
    --init CHECKPOINT`."""
    if episodes < 1:
        raise typer.BadParameter("--episodes must be at least 1", param_hint="--episodes")
    if first < 0:
        raise typer.BadParameter("--first must be >= 0", param_hint="--first")
    collect(out, episodes, round_index, checkpoint or None, label_every, first=first)
