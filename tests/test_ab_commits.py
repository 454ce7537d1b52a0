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


def test_the_report_gives_each_versions_median_and_the_pairs_ratios():
    """Four rounds, head 0.8 × base in three pairs and 1.2 × in one, on a VM whose speed halves
    between rounds: the medians of each version move with the VM, the pairs' ratios do not — their
    median (0.8) and quartiles are what the report compares the versions by."""
    def part_times(scale):
        return [s * scale for s in (0.2, 0.5, 0.6)]

    pairs = {"equidreamer:D_1": [(part_times(k), part_times(k * r))
                                 for k, r in ((1.0, 0.8), (2.0, 0.8), (1.0, 1.2), (2.0, 0.8))]}
    args = argparse.Namespace(models=("equidreamer:D_1",), rounds=4)
    text = ab_commits.report(args, {"base": "aaa", "head": "bbb+modified"}, pairs)
    assert "Versions: base aaa, head bbb+modified." in text
    row = next(line for line in text.splitlines() if line.startswith("| equidreamer:D_1 | world model |"))
    # base 500, 1000, 500, 1000 ms: median 750; head 400, 800, 600, 800: median 700
    assert row == "| equidreamer:D_1 | world model | 750.0 ms | 700.0 ms | **0.800×** | 0.800–0.900 |"
