"""benchmarks/precision_drift.py: float32 and bfloat16 traces of one update's forward passes against
float64, from the same weights and noise — so float32 sits at its own rounding and bfloat16 above it."""
import sys
from pathlib import Path

from dreamer import train

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import precision_drift  # noqa: E402 - needs the sys.path entry above

from test_train import TINY  # noqa: E402


def test_each_precision_is_traced_against_float64_with_the_same_weights_and_noise(tmp_path, monkeypatch):
    run = tmp_path / "run"
    assert train.main([*TINY, f"logdir={run}", "task=cartpole_swingup"]) == 0
    errors, shapes = precision_drift.measure(run, batches=1, log=lambda m: None)
    assert set(errors) == {"float32", "bfloat16"}
    for key, f32 in errors["float32"].items():
        steps = shapes["window"] if key.startswith("window/") else shapes["horizon"]
        assert len(f32) in (steps, steps + 1), key  # the target value has the start's step too
        # a different weight, batch or noise draw would give errors of order 1, not float32's rounding;
        # the two-hot means (rewards, values) of this barely trained model are near zero, a cancellation
        # of bins up to ±20 in symlog space, so only the states are held to float32's level itself
        if key.split("/")[1] in ("h", "posterior mean", "kl_dyn", "actor mean"):
            assert f32.max() < 1e-5, key
        assert errors["bfloat16"][key].max() > 10 * f32.max(), key

    argv = ["precision_drift.py", "--run", str(run), "--batches", "1", "--out", str(tmp_path / "drift.md")]
    monkeypatch.setattr(sys, "argv", argv)
    assert precision_drift.main() == 0
    text = (tmp_path / "drift.md").read_text()
    assert "| window: h |" in text and "| horizon: λ-return |" in text
