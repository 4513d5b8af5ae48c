"""Like-for-like mounts in the closed loop: each row says which mount the localizer and the planner used,
and with ``--mount estimated`` no planner is handed the true mount."""

from __future__ import annotations

import pytest

from eval.closed_loop import EpisodeRunner, NavSettings
from eval.episodes import EpisodeSpec, NavJob


@pytest.mark.parametrize(("mode", "planner_mounts"), [("given", {"given"}), ("estimated", {"estimated", "none"})])
def test_rows_carry_the_planner_mount_beside_the_localizers(mode: str, planner_mounts: set[str]) -> None:
    settings = NavSettings(width=32, height=24, max_seconds=1.0, mount=mode)
    runner = EpisodeRunner([], settings)
    try:
        row = runner.run(NavJob("dijkstra" if "dijkstra" in _planners() else "astar", "oracle",
                                EpisodeSpec("home", 0, 0, 0, "dev")))
    finally:
        runner.close()
    assert row["planner_mount"] in planner_mounts, row
    assert row["mount"] in ("given", "estimated", "none")
    if mode == "estimated":
        assert row["mount"] != "given" and row["planner_mount"] != "given"


def test_the_summary_and_table_one_show_both_mounts() -> None:
    from eval.nav_metrics import summarize, table_one

    rows = [{"planner": "p", "localizer": "oracle", "family": "home", "scene": i, "pair": 0, "seed": 0,
             "split": "test", "outcome": "success", "success": True, "success_05": True, "spl": 1.0, "ne_m": 0.2,
             "mount": "given", "planner_mount": "estimated", "pose_source": "localizer:oracle"} for i in range(3)]
    s = summarize(rows)
    assert s[0]["planner_mount"] == "estimated" and s[0]["mount"] == "given"
    table = table_one(s)
    assert "Planner mount" in table and "None" not in table  # an interval the data cannot give is left out


def _planners() -> list[str]:
    import planners

    return list(planners.available())
