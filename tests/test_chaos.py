"""The kill test's short version (benchmarks/chaos.py runs 20 kills): three SIGKILLs, the second
inside a checkpoint write, each resumed with the same command, every invariant kept."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import chaos  # noqa: E402 - needs the sys.path entry above


def test_three_kills_lose_nothing(tmp_path):
    results = chaos.run(tmp_path, kills=3, seed=0, log=lambda line: None, steps=1600, window=(4.0, 8.0))
    assert len(results) == 3 and results[1]["when"].startswith("during a write (")
    assert "checkpoint" in results[1]["when"], results[1]
    assert all(r["ok"] for r in results), results
    assert all(r["lost"] <= chaos.INTERVAL for r in results)
