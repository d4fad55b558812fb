"""bench/campaign.py's folder layout: a lease's run folder (run_name) lands in its seed's results
folder (seed_dir), and a run cut short never replaces a finished seed."""

from __future__ import annotations

import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import campaign  # noqa: E402


def _run(folder: pathlib.Path, last_step: int, ret: float) -> None:
    folder.mkdir(parents=True)
    (folder / "config.json").write_text("{}")
    (folder / "metrics.jsonl").write_text(json.dumps({"step": last_step, "eval/return_mean": ret}) + "\n")


def test_collect_keeps_each_seed_where_the_table_reads_it(tmp_path, monkeypatch):
    monkeypatch.setattr(campaign, "RESULTS", tmp_path / "results")
    _run(tmp_path / "lease1" / campaign.run_name("elvis", "cartpole_swingup", 1), campaign.STEPS, 612.0)
    assert campaign.collect(tmp_path / "lease1") == ["elvis/cartpole_swingup/seed1: done"]
    assert campaign.final_eval(campaign.seed_dir("elvis", "cartpole_swingup", 1)) == 612.0
    _run(tmp_path / "lease2" / campaign.run_name("elvis", "cartpole_swingup", 1), 20_000, 100.0)
    assert campaign.collect(tmp_path / "lease2") == []  # short: the finished seed stays
    assert campaign.final_eval(campaign.seed_dir("elvis", "cartpole_swingup", 1)) == 612.0
