"""``logogeo train select`` (eval.selection): a checkpoint chosen by a rule on the val split, never on test."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from _cli import run_cli  # noqa: E402

from eval.selection import load_candidate, select, spread_table  # noqa: E402
from logogeo.checkpoint import file_digest, save_state_dict  # noqa: E402


def _run(tmp: Path, name: str, seed: int) -> Path:
    run = tmp / name
    run.mkdir()
    model = torch.nn.Linear(2, 2)
    torch.manual_seed(seed)
    torch.nn.init.normal_(model.weight)
    save_state_dict(model, run / "model.safetensors", {"train_config": {"seed": seed, "steps": 100},
                                                       "summary": {"step": 100}})
    lines = [{"step": s, "val_diffusion": 0.1 / s, "val_critic": 0.4, "val_ade_m": 0.2} for s in (50, 100)]
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(d) for d in lines) + "\n")
    return run


def _val(tmp: Path, name: str, run: Path, wins: dict[str, int], n: int = 10, split: str = "val",
         digest: str | None = None) -> Path:
    val = tmp / name
    (val / "episodes").mkdir(parents=True)
    d = digest or file_digest(run / "model.safetensors")
    rows = [{"planner": "logoplanner", "split": split, "family": fam, "weights": f"logoplanner:{d}",
             "status": "ok", "success": i < k, "success_05": i < k // 2}
            for fam, k in wins.items() for i in range(n)]
    (val / "episodes" / "results.json").write_text(json.dumps(rows))
    return val


def test_median_rule_picks_the_typical_seed_and_best_the_top(tmp_path: Path) -> None:
    runs = [_run(tmp_path, f"s{i}", i) for i in range(3)]
    wins = [{"home": 2, "commercial": 5}, {"home": 6, "commercial": 7}, {"home": 4, "commercial": 5}]
    cands = [load_candidate(r, _val(tmp_path, f"v{i}", r, w)) for i, (r, w) in enumerate(zip(runs, wins))]
    assert [c.total()[0] for c in cands] == [7, 13, 9]
    assert cands[1].seed == 1 and cands[1].steps == 100
    assert select(cands, "median") == 2
    assert select(cands, "best") == 1
    # a tie at the median goes to the earliest run with the median figures
    tied = [cands[2], cands[0], cands[2]]
    assert select(tied, "median") == 0 and select([cands[0], cands[2], cands[2]], "median") == 1
    table = spread_table(cands, chosen=2)
    assert "(chosen)" in table and "mean ± sd" in table
    assert "20.0 [" in table  # 2/10 on home with its exact interval
    # a failed episode counts against its run
    rows = json.loads((cands[1].val / "episodes" / "results.json").read_text())
    for r in rows:
        r["status"] = "failed"
    (cands[1].val / "episodes" / "results.json").write_text(json.dumps(rows))
    assert load_candidate(runs[1], cands[1].val).total()[0] == 0


def test_refuses_test_split_and_foreign_weights(tmp_path: Path) -> None:
    a, b = _run(tmp_path, "a", 0), _run(tmp_path, "b", 1)
    with pytest.raises(ValueError, match="val split only"):
        load_candidate(a, _val(tmp_path, "va", a, {"home": 3}, split="test"))
    with pytest.raises(ValueError, match="digest"):
        load_candidate(a, _val(tmp_path, "vb", b, {"home": 3}))
    with pytest.raises(FileNotFoundError, match="episode rows"):
        load_candidate(a, tmp_path / "nothing")
    c1 = load_candidate(a, _val(tmp_path, "v1", a, {"home": 3}, n=10))
    c2 = load_candidate(b, _val(tmp_path, "v2", b, {"home": 3}, n=8))
    with pytest.raises(ValueError, match="different episodes"):
        select([c1, c2])


def test_command_writes_the_selection(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    runs = [_run(tmp_path, f"s{i}", i) for i in range(3)]
    vals = [_val(tmp_path, f"v{i}", r, {"home": k}) for i, (r, k) in enumerate(zip(runs, (3, 1, 2)))]
    args = ["train", "select", *runs]
    for v in vals:
        args += ["--val", v]
    code, out, err = run_cli(capsys, *args, "--out", tmp_path / "sel")
    assert code == 0, out + err
    summary = json.loads((tmp_path / "sel" / "selection.json").read_text())
    assert summary["chosen"] == str(runs[2]) and summary["rule"] == "median"
    assert (tmp_path / "sel" / "curves.png").is_file()
    code, out, err = run_cli(capsys, "train", "select", runs[0], "--val", vals[0], "--val", vals[1])
    assert code == 2 and "one val folder per run" in out + err
