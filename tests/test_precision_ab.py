"""benchmarks/precision_ab.py: both precisions continue a run on the same batches, and the comparison
of their losses is the one its report states."""
import sys
from pathlib import Path

import numpy as np
import pytest

from dreamer import train

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import precision_ab  # noqa: E402 - needs the sys.path entry above

from test_train import TINY  # noqa: E402


def test_arms_continue_the_run_on_the_same_batches_and_the_report_compares_them(tmp_path, monkeypatch):
    run = tmp_path / "run"
    assert train.main([*TINY, f"logdir={run}", "task=cartpole_swingup"]) == 0
    out = tmp_path / "ab"
    arms = {(p, s): precision_ab.run_arm(run, p, s, 4, precision_ab.arm_path(out, p, s), log=lambda m: None)
            for p in ("float32", "bfloat16") for s in (0, 1)}
    again = precision_ab.run_arm(run, "float32", 0, 4, tmp_path / "again.csv", log=lambda m: None)
    assert [r["loss/world_model"] for r in again] == [r["loss/world_model"] for r in arms["float32", 0]]
    # the batches are the same for every arm: the first world-model update has no training noise to
    # differ by except the latent samples, so the seeds' first losses differ but stay close
    first = {arm: rows[0]["loss/world_model"] for arm, rows in arms.items()}
    assert first["float32", 0] != first["float32", 1]
    assert first["bfloat16", 0] == pytest.approx(first["float32", 0], rel=0.05)
    assert precision_ab.read_arm(precision_ab.arm_path(out, "float32", 1)) == arms["float32", 1]

    # the script: every arm's file is complete, so nothing is rerun and the report is written
    monkeypatch.setattr(precision_ab, "run_arm", lambda *a, **k: pytest.fail("a complete arm was rerun"))
    argv = ["precision_ab.py", "--run", str(run), "--updates", "4", "--threads", "1", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    assert precision_ab.main() == 0
    text = (tmp_path / "ab.md").read_text()
    assert "| loss/world_model |" in text and "Median update: float32" in text


def test_the_comparison_is_window_means_of_seed_spread_and_precision_gap():
    def rows(values):
        return [{"loss/reward": v} for v in values]

    arms = {("float32", 0): rows([1, 1, 2, 2]), ("float32", 1): rows([3, 3, 2, 2]),
            ("bfloat16", 0): rows([1, 1, 3, 3]), ("bfloat16", 1): rows([3, 3, 2, 2])}
    (t,) = precision_ab.compare(arms, window=2)
    # windows: f32 s0 (1, 2), s1 (3, 2) → spread mean(2, 0) = 1; gap: s0 (0, 1), s1 (0, 0) → mean 0.25
    assert t["metric"] == "loss/reward" and t["spread"] == 1.0 and t["gap"] == 0.25
    assert t["last"] == {"float32-s0": 2.0, "float32-s1": 2.0, "bfloat16-s0": 3.0, "bfloat16-s1": 2.0}
    means = precision_ab.window_means(rows([1, 2, 3, 4, 5]), "loss/reward", 2)
    np.testing.assert_array_equal(means, [1.5, 3.5])
