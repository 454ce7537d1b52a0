"""The replay: bounded memory, uniform contiguous sequences, incremental persistence and restore."""
import numpy as np
import pytest

from dreamer.replay import Replay, stored_steps

SPEC = {"embed": ((4,), np.float16), "action": ((1,), np.float32), "reward": ((), np.float32),
        "cont": ((), np.float32), "is_first": ((), bool)}


def _step(t):
    return {"embed": np.full(4, t % 1000), "action": [t], "reward": t, "cont": 1.0, "is_first": t % 25 == 0}


def test_memory_is_allocated_once_and_sequences_are_contiguous():
    replay = Replay(100, SPEC)
    buffers = {k: v.ctypes.data for k, v in replay.data.items()}
    for t in range(1000):
        replay.add(_step(t))
    assert len(replay) == 100 and {k: v.ctypes.data for k, v in replay.data.items()} == buffers
    batch = replay.sample(64, 16, np.random.default_rng(0))
    assert batch["embed"].shape == (64, 16, 4) and str(batch["embed"].dtype) == "torch.float16"
    r = batch["reward"].numpy()
    assert np.all(np.diff(r, axis=1) == 1), "a sequence must be consecutive steps"
    assert r.min() >= 900 and r.max() <= 999, "only the newest `capacity` steps"
    with pytest.raises(ValueError, match="fewer than one sequence"):
        Replay(10, SPEC).sample(1, 5, np.random.default_rng(0))


def test_restore_after_a_crash_and_at_a_checkpoint(tmp_path):
    replay = Replay(60, SPEC, tmp_path, chunk=16)
    for t in range(130):
        replay.add(_step(t))
    replay.flush()  # the agent's checkpoint at step 130
    replay.prune(130)
    for t in range(130, 150):
        replay.add(_step(t))
    # a "kill -9" at 150: chunks [128, 130) (checkpoint) and [130, 146) are on disk, 4 steps were not
    again = Replay(60, SPEC, tmp_path, chunk=16)
    again.restore()
    assert again.total == 146 and len(again) == 60
    assert {int(v) for v in again.data["reward"]} == set(range(86, 146))
    # resume from a checkpoint taken at step 130: later steps are dropped from memory and disk
    at_checkpoint = Replay(60, SPEC, tmp_path, chunk=16)
    at_checkpoint.restore(total=130)
    assert at_checkpoint.total == 130 and (
        {int(v) for v in at_checkpoint.data["reward"]} == set(range(70, 130))
    )
    for t in range(130, 140):
        at_checkpoint.add(_step(t))
    at_checkpoint.flush()
    at_checkpoint.prune(140)
    final = Replay(60, SPEC, tmp_path, chunk=16)
    final.restore()
    assert final.total == 140 and {int(v) for v in final.data["reward"]} == set(range(80, 140))
    # disk stays bounded: chunks entirely older than the capacity are gone
    assert all(int(p.stem.split("-")[1]) > 140 - 60 for p in tmp_path.glob("*.npz"))


def test_stored_steps_reads_every_chunk_in_order_and_changes_nothing(tmp_path):
    """What a probe of a run reads: all the chunks on disk in collection order (more than the
    ring's capacity holds), a partial write ignored, the files left as they were."""
    replay = Replay(20, SPEC, tmp_path, chunk=16)
    for t in range(50):
        replay.add(_step(t))
    replay.flush()
    (tmp_path / "000000000050-000000000066.tmp.npz").write_bytes(b"partial")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    steps = stored_steps(tmp_path, ["reward", "is_first"])
    assert steps["reward"].tolist() == list(range(50))
    assert steps["is_first"].tolist() == [t % 25 == 0 for t in range(50)]
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    with pytest.raises(ValueError, match="holds no replay chunks"):
        stored_steps(tmp_path / "empty", ["reward"])


def test_pruning_keeps_what_the_last_durable_checkpoint_needs(tmp_path):
    """Past capacity, a new checkpoint's flush must not delete what the previous one needs: a kill
    between the flush and the new checkpoint file resumes from the previous checkpoint."""
    replay = Replay(40, SPEC, tmp_path, chunk=16)
    for t in range(100):
        replay.add(_step(t))
    replay.flush()
    replay.prune(100)  # checkpoint A at 100 needs steps [60, 100)
    for t in range(100, 170):
        replay.add(_step(t))
    replay.flush()  # checkpoint B at 170 would be written now: "kill -9" before it is
    resumed = Replay(40, SPEC, tmp_path, chunk=16)
    resumed.restore(total=100)
    assert resumed.total == 100 and {int(v) for v in resumed.data["reward"]} == set(range(60, 100))


def test_a_failed_chunk_write_leaves_no_partial_file(tmp_path, monkeypatch):
    import errno

    from dreamer.storage import StorageError

    replay = Replay(40, SPEC, tmp_path, chunk=1000)
    for t in range(10):
        replay.add(_step(t))

    def full(f, **arrays):
        f.write(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    with pytest.raises(StorageError, match="no space left on the device of .* free space there"):
        replay.flush()
    assert list(tmp_path.iterdir()) == []
