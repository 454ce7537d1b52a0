"""benchmarks/ab_commits.py: which models it takes, and how its report reads the rounds."""
import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import ab_commits  # noqa: E402 - needs the sys.path entry above


def test_models_are_the_speed_benchmarks_contenders_by_kind_and_group():
    assert ab_commits.models("dreamer_plus:C_1,equidreamer:C_4") == ("dreamer_plus:C_1", "equidreamer:C_4")
    with pytest.raises(argparse.ArgumentTypeError,
                       match="unknown model 'equidreamer:D_9'; valid: dreamer_plus:C_1"):
        ab_commits.models("equidreamer:D_9")


def test_the_report_gives_each_versions_median_their_ratio_and_each_rounds_ratio():
    """Three rounds, head 0.8 × base in two and 1.0 × in the slow third: the medians are compared
    (not the means), and each round's ratio is listed so that the spread shows."""
    def side(code, scale):
        return {"code": code, "times": {"equidreamer:D_1": [s * scale for s in (0.2, 0.5, 0.6)]}}

    rounds = [{"base": side("aaa", k), "head": side("bbb+modified", k * r)}
              for k, r in ((1.0, 0.8), (1.1, 0.8), (2.0, 1.0))]
    args = argparse.Namespace(models=("equidreamer:D_1",), rounds=3, reps=5)
    text = ab_commits.report(args, rounds)
    assert "Versions: base aaa, head bbb+modified." in text
    row = next(line for line in text.splitlines() if line.startswith("| equidreamer:D_1 | world model |"))
    # base median 0.5 × 1.1 = 550 ms; head median of 400, 440, 1000 ms = 440 ms
    assert row == "| equidreamer:D_1 | world model | 550.0 ms | 440.0 ms | **0.800×** | 0.800, 0.800, 1.000 |"
