"""Training of the solver head's correspondence weights (:mod:`localizers.implicit.solver`).

``python -m localizers.implicit.solver_train --data .cache/implicit_data_v5 \
--out localizers/implicit/solver.safetensors``
(the shipped file's command, seed and data digest are in its metadata).

1. :func:`build_pairs`: frame pairs of one split of the implicit model's frame cache
   (:mod:`localizers.implicit.data`: noisy RGB-D through the sensor model, a sensor draw per scene), consecutive
   and (``gaps``) two apart within an episode; their correspondences
   (:func:`~localizers.implicit.solver.correspondences`)
   lifted with the episode's **true** mount (what the floor fit estimates at inference), padded to a common size;
   the target is the true chassis increment ``T_{k-1}_k``.
2. :func:`train`: :class:`WeightNet` (the two weight MLPs) trained end to end through the differentiable solve
   (:func:`~localizers.implicit.solver.solve`, float64 torch) on the increment error of every state (the last
   counts most), Adam, a fixed seed.
3. :func:`evaluate`: the increment error on the validation split with the numpy inference path, in the terms of
   the regression head's validation (``inc_trans_mm``, ``inc_yaw_deg``, ``inc_scale_pct``: the previous chassis
   pose in the current chassis frame).

Hyper-parameters are chosen on the validation split (split 1) only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from localizers.implicit.solver import (
    DYNAMIC_FEATURES,
    FORMAT,
    STATIC_FEATURES,
    NumpyWeights,
    SolverSettings,
    correspondences,
    flow_engine,
    frame_inputs,
    load_cv2,
    solve,
)
from logogeo.lie.matrix import rigid_inverse, wrap_angle, xytheta_between, xytheta_inverse
from logogeo.mount import mount_matrix

__all__ = ["WeightNet", "build_pairs", "train", "evaluate", "main"]

KEYS = ("points0", "points1", "has1", "target", "static", "mask")


class WeightNet(torch.nn.Module):
    """The two weight MLPs: ``net0`` on the static features (the Procrustes start), ``net1`` on the static and
    dynamic ones (every Gauss-Newton step); the static features are standardised with ``mean`` / ``std``."""

    def __init__(self, hidden: int = 32, mean: np.ndarray | None = None, std: np.ndarray | None = None) -> None:
        super().__init__()
        F, D = len(STATIC_FEATURES), len(DYNAMIC_FEATURES)
        self.register_buffer("mean", torch.as_tensor(np.zeros(F) if mean is None else mean, dtype=torch.float64))
        self.register_buffer("std", torch.as_tensor(np.ones(F) if std is None else std, dtype=torch.float64))

        def mlp(n_in: int) -> torch.nn.Sequential:
            return torch.nn.Sequential(torch.nn.Linear(n_in, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, hidden),
                                       torch.nn.ReLU(), torch.nn.Linear(hidden, 1))

        self.net0, self.net1 = mlp(F), mlp(F + D)
        with torch.no_grad():  # start near uniform weights of 0.73
            for net in (self.net0, self.net1):
                net[-1].weight.mul_(0.1)
                net[-1].bias.fill_(1.0)
        self.double()

    def forward(self, step: int, features: torch.Tensor) -> torch.Tensor:
        F = self.mean.shape[0]
        h = torch.cat([(features[..., :F] - self.mean) / self.std, features[..., F:]], dim=-1)
        return torch.sigmoid((self.net0 if step == 0 else self.net1)(h)[..., 0])


# ------------------------------------------------------------------------------ data
def pair_indices(episode: np.ndarray, split: np.ndarray, which: int, gaps: tuple[int, ...]) -> np.ndarray:
    """``(P, 2)`` frame index pairs ``(i, i + gap)`` of split ``which`` within one episode."""
    out = []
    for g in gaps:
        i = np.arange(len(episode) - g)
        ok = (episode[i] == episode[i + g]) & (split[i] == which)
        out.append(np.stack([i[ok], i[ok] + g], axis=-1))
    return np.concatenate(out)


def build_pairs(folder: str | Path, which: int, settings: SolverSettings, gaps: tuple[int, ...] = (1,),
                limit: int = 0, max_points: int = 0, seed: int = 0) -> dict[str, np.ndarray]:
    """Padded correspondences of (at most ``limit``, drawn with ``seed``) frame pairs of split ``which``.

    Returns ``points0`` ``(P, M, 3)``, ``points1``, ``target`` ``(P, M, 2)``, ``static`` ``(P, M, F)``, ``has1``,
    ``mask`` ``(P, M)`` (float), ``T_cam_base`` ``(P, 4, 4)``, ``truth`` ``(P, 3)`` (``T_{k-1}_k``), ``focal``
    ``(P,)`` and ``pairs`` ``(P, 2)``. ``max_points`` > 0 keeps a random subset of that many per pair.
    """
    load_cv2().setNumThreads(1)
    folder = Path(folder)
    meta = json.loads((folder / "meta.json").read_text())
    from logogeo.camera import PinholeCamera

    c = meta["camera"]
    camera = PinholeCamera(c["fx"], c["fy"], c["cx"], c["cy"], c["width"], c["height"])
    arr = {k: np.load(folder / f"{k}.npy", mmap_mode="r") for k in ("rgb", "depth")}
    pose, mount = np.load(folder / "pose.npy"), np.load(folder / "mount.npy")
    pairs = pair_indices(np.load(folder / "episode.npy"), np.load(folder / "split.npy"), which, gaps)
    rng = np.random.default_rng(seed)
    if limit and len(pairs) > limit:
        pairs = pairs[np.sort(rng.choice(len(pairs), limit, replace=False))]
    engine = flow_engine(settings.preset, settings.finest_scale)
    items, Tcb = [], []
    for i, j in pairs:
        T_base_cam = mount_matrix(float(mount[i, 0]), float(mount[i, 1]))
        corr = correspondences(frame_inputs(arr["rgb"][i], arr["depth"][i]),
                               frame_inputs(arr["rgb"][j], arr["depth"][j]), camera, T_base_cam, settings, engine)
        keep = np.arange(len(corr))
        if max_points and len(keep) > max_points:
            keep = np.sort(rng.choice(len(keep), max_points, replace=False))
        items.append({"points0": corr.points0[keep], "points1": corr.points1[keep], "has1": corr.has1[keep],
                      "target": corr.target[keep], "static": corr.static[keep]})
        Tcb.append(rigid_inverse(T_base_cam))
    M = max(1, max(len(it["points0"]) for it in items))
    out = {k: np.zeros((len(items), M, *items[0][k].shape[1:]), np.float32 if k == "static" else np.float64)
           for k in KEYS if k != "mask"}
    out["mask"] = np.zeros((len(items), M))
    for n, it in enumerate(items):
        m = len(it["points0"])
        for k in it:
            out[k][n, :m] = it[k]
        out["mask"][n, :m] = 1.0
    out["T_cam_base"] = np.stack(Tcb)
    out["truth"] = xytheta_between(pose[pairs[:, 0]], pose[pairs[:, 1]])
    out["focal"] = np.full(len(items), camera.fx)
    out["size"] = np.array([camera.width, camera.height])
    out["pairs"] = pairs
    return out


# ------------------------------------------------------------------------------ training
def increment_error(est: Any, truth: Any) -> tuple[Any, Any]:
    """Translation (m) and |yaw| (rad) error of the previous chassis pose in the current frame, ``inverse(x)``."""
    e = xytheta_inverse(est) - xytheta_inverse(truth)
    return (e[..., 0] ** 2 + e[..., 1] ** 2 + 1e-12) ** 0.5, abs(wrap_angle(e[..., 2]))


def _torch_batch(data: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, torch.Tensor]:
    b = {k: torch.from_numpy(np.ascontiguousarray(data[k][idx])).double() for k in (*KEYS, "T_cam_base", "truth")}
    used = int(b["mask"].sum(0).nonzero().max()) + 1 if b["mask"].any() else 1
    for k in KEYS:
        b[k] = b[k][:, :used]
    return b


def train(data: dict[str, np.ndarray], settings: SolverSettings, steps: int = 2000, batch: int = 32,
          lr: float = 3e-3, seed: int = 0, log: Any = print) -> WeightNet:
    """Train the weight MLPs on ``data`` (:func:`build_pairs`); the loss is the mean over pairs of
    ``sum_k 0.5^(K - k) (translation error mm + yaw error mrad)`` over the solve's states ``k``."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    valid = data["mask"] > 0
    static = data["static"][valid].astype(np.float64)
    net = WeightNet(settings.hidden, static.mean(0), static.std(0) + 1e-6)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    focal = float(data["focal"][0])
    t0 = time.perf_counter()
    for step in range(steps):
        b = _torch_batch(data, rng.choice(len(data["truth"]), batch, replace=False))
        states, _ = solve(b, b["T_cam_base"], net, settings, focal)
        K = len(states) - 1
        loss = 0.0
        for k, x in enumerate(states):
            et, er = increment_error(x[..., :3], b["truth"])
            loss = loss + 0.5 ** (K - k) * (1000.0 * et + 1000.0 * er).mean()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
        opt.step()
        sched.step()
        if step % 100 == 0 or step == steps - 1:
            log(f"step {step}: loss {float(loss):.3f} ({time.perf_counter() - t0:.0f} s)")
    return net


def numpy_weights(net: WeightNet) -> NumpyWeights:
    """The numpy inference twin of ``net``."""
    return NumpyWeights({k: v.detach().double().numpy() for k, v in net.state_dict().items()})


def evaluate(data: dict[str, np.ndarray], weights: Any, settings: SolverSettings) -> dict[str, float]:
    """Increment errors of the numpy solve over ``data`` (one pair at a time, as at inference)."""
    et, er, norm = [], [], []
    focal = float(data["focal"][0])
    for n in range(len(data["truth"])):
        m = data["mask"][n] > 0
        b = {k: data[k][n][m] for k in KEYS}
        states, _ = solve(b, data["T_cam_base"][n], weights, settings, focal)
        t, r = increment_error(states[-1][:3], data["truth"][n])
        et.append(float(t))
        er.append(float(r))
        norm.append(math.hypot(*xytheta_inverse(data["truth"][n])[:2]))
    et, er = np.array(et), np.array(er)
    return {"inc_trans_mm": 1000 * float(et.mean()), "inc_yaw_deg": float(np.degrees(er).mean()),
            "inc_scale_pct": 100 * float(et.mean() / max(np.mean(norm), 1e-9)),
            "inc_trans_mm_median": 1000 * float(np.median(et)), "pairs": len(et)}


def uniform(step: int, features: Any) -> Any:
    """Weights of 1 for every correspondence (the unweighted solve, a baseline)."""
    return features[..., 0] * 0 + 1.0


def save(net: WeightNet, settings: SolverSettings, path: str | Path, extra: dict[str, Any]) -> Path:
    """Write ``net`` with ``settings`` and ``extra`` as metadata (a :data:`~localizers.implicit.solver.FORMAT` file)."""
    from logogeo.checkpoint import save_state_dict

    return save_state_dict(net, path, {"format": FORMAT, "settings": settings.to_json(), **extra})


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m localizers.implicit.solver_train", description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="the implicit model's frame cache (localizers/implicit/data.py)")
    p.add_argument("--out", default="", help="write the weights here (.safetensors); empty: evaluate only")
    p.add_argument("--settings", default="{}", help="JSON of SolverSettings fields")
    p.add_argument("--train-pairs", type=int, default=12000)
    p.add_argument("--val-pairs", type=int, default=1000, help="0 = every consecutive pair of the split")
    p.add_argument("--max-points", type=int, default=384, help="correspondences kept per training pair")
    p.add_argument("--gaps", default="1,2", help="frame gaps of the training pairs")
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval", default="", help="evaluate this weights file on the validation pairs (no training)")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    settings = SolverSettings.from_json(a.settings)
    if a.eval:
        from localizers.implicit.solver import load_solver

        weights, settings, _ = load_solver(a.eval)
    t0 = time.perf_counter()
    val = build_pairs(a.data, 1, settings, (1,), a.val_pairs, 0, a.seed)
    print(f"val: {len(val['truth'])} pairs ({time.perf_counter() - t0:.0f} s); uniform weights:",
          json.dumps(evaluate(val, uniform, settings)))
    if a.eval:
        print(f"{a.eval}:", json.dumps(evaluate(val, weights, settings)))
        return 0
    if a.steps <= 0:
        return 0
    gaps = tuple(int(g) for g in a.gaps.split(","))
    data = build_pairs(a.data, 0, settings, gaps, a.train_pairs, a.max_points, a.seed)
    print(f"train: {len(data['truth'])} pairs ({time.perf_counter() - t0:.0f} s)")
    net = train(data, settings, a.steps, a.batch, a.lr, a.seed)
    metrics = evaluate(val, numpy_weights(net), settings)
    print("learned weights:", json.dumps(metrics))
    if a.out:
        from localizers.implicit.data import cache_digest

        args = argv if argv is not None else sys.argv[1:]
        save(net, settings, a.out, {
            "command": "python -m localizers.implicit.solver_train " + " ".join(args), "seed": a.seed,
            "data": str(a.data), "data_digest": cache_digest(a.data), "val": metrics,
            "size": [int(val["size"][0]), int(val["size"][1])], "train_pairs": len(data["truth"]), "gaps": list(gaps),
            "mount": "the true mount of each episode (what the floor fit estimates at inference)"})
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
