"""Malformed input, as users give it: every command answers with exit status 2 and one line that
names the valid choices — no traceback, no half-written run folder, existing run data untouched."""
import json

import pytest
import torch

from dreamer import ablate, evaluate, export, pretrain_encoder, report, sweep, train
from envs import audit

from test_train import TINY


def _snapshot(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def existing(tmp_path_factory):
    """A finished tiny run, the existing data that no bad command may change."""
    root = tmp_path_factory.mktemp("existing")
    assert train.main([*TINY, "task=cartpole_swingup", "steps=80", f"logdir={root / 'run'}"]) == 0
    return root


def _corrupt_config(run):
    (run / "config.json").write_text("{not json")


def _truncate_chunk(run):
    chunk = sorted((run / "replay").glob("*.npz"))[0]
    chunk.write_bytes(chunk.read_bytes()[:100])


def _other_encoder(run):
    """The run's record names an encoder other than the one this command builds."""
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "encoder_sha": "0123456789ab"}))


def _wrong_weights(run):
    torch.save({"conv.weight": torch.zeros(3)}, run.parent / "not_resnet.pt")


RUN = "{run}"  # the existing run's folder; a copy for cases that corrupt it
CASES = [
    # (id, command, arguments, what the one line must say, preparation of the run's copy)
    ("train unknown key", train, ["stepz=3"], "unknown key 'stepz'; valid keys: task, agent", None),
    ("train unknown model key", train, ["model.unitz=3"], "valid keys of model: units", None),
    ("train wrong type", train, ["steps=many"], "steps must be int, got 'many'", None),
    ("train negative steps", train, ["steps=-5"], "steps must be >= 1, got -5", None),
    ("train zero batch", train, ["batch=0"], "batch must be >= 1, got 0", None),
    ("train zero max_nonfinite", train, ["max_nonfinite=0"], "max_nonfinite must be >= 1", None),
    ("train unknown agent", train, ["agent=dreamer"], "valid: equidreamer, dreamer_plus, dreamerv3", None),
    ("train unknown task", train, ["task=cartpole"], "valid tasks:", None),
    ("train unknown recipe", train, ["recipe=best"],
     "valid: paper_table2, table2_backprop, critic_fast, critic_fast_entropy, paper_code, dreamerv3_2024",
     None),
    ("train bad actor_grad", train, ["model.actor_grad=pathwise"],
     "actor_grad must be one of reinforce, backprop", None),
    ("train bad critic_target", train, ["model.critic_target=fast"],
     "critic_target must be one of slow, online", None),
    ("train zero field_multiple", train, ["model.field_multiple=0"],
     "field_multiple must be a positive integer, got 0", None),
    ("train negative burn_in", train, ["model.burn_in=-2"],
     "burn_in must be a count of steps >= 0, got -2", None),
    ("train negative imag_last", train, ["model.imag_last=-1"],
     "imag_last must be a count of steps >= 0 (0: every step), got -1", None),
    ("train bad precision", train, ["precision=fp8"],
     "precision must be one of auto, float32, bfloat16", None),
    ("train bad device", train, ["device=tpu"], "device must be auto, cpu or cuda[:N]", None),
    ("train bad encoder weights", train, ["encoder.weights=best"],
     "valid: auto, imagenet, in_domain, random", None),
    ("train bad pretrain source", train, ["encoder.pretrain_source=replay"], "valid: policy, states", None),
    ("train not key=value", train, ["cartpole"], "arguments are key=value", None),
    ("train missing imagenet file", train, ["encoder.weights=imagenet", "encoder.imagenet_path=/no/such.pth"],
     "does not exist", None),
    ("train weights of another architecture", train,
     ["encoder.weights=imagenet", "encoder.imagenet_path={root}/not_resnet.pt"],
     "is not a torchvision ResNet-18 state dict", _wrong_weights),
    ("train states source on manipulation", train,
     ["task=block_pulling", "encoder.weights=in_domain", "encoder.pretrain_source=states"],
     "use pretrain_source=policy", None),
    ("train logdir is a file", train, ["logdir={root}/afile"], "is a file; give a directory", None),
    ("train checkpoint of other settings", train, ["logdir={run}", "model.units=32"],
     "other settings (model)", None),
    ("train corrupt checkpoint", train, ["logdir={run}"], "is corrupt or unreadable",
     lambda run: (run / "checkpoint.pt").write_bytes(b"garbage")),
    ("train truncated replay chunk", train, ["logdir={run}", "steps=160"],
     "is unreadable (", _truncate_chunk),
    ("evaluate no checkpoint", evaluate, ["logdir={root}/nothing"], "no checkpoint in", None),
    ("export no checkpoint", export, ["logdir={root}/nothing", "out={root}/weights"], "no checkpoint in",
     None),
    ("export corrupt checkpoint", export, ["logdir={run}", "out={root}/weights"], "is corrupt or unreadable",
     lambda run: (run / "checkpoint.pt").write_bytes(b"garbage")),
    ("export into a file", export, ["logdir={run}", "out={root}/afile"], "cannot create", None),
    ("export without out", export, ["logdir={run}"], "give out=<folder>", None),
    ("evaluate zero episodes", evaluate, ["logdir={run}", "episodes=0"],
     "episodes must be >= 1, got 0", None),
    ("evaluate zero threads", evaluate, ["logdir={run}", "threads=0"], "threads must be >= 1, got 0", None),
    ("evaluate bad values flag", evaluate, ["logdir={run}", "values=maybe"],
     "values must be true or false", None),
    ("evaluate probe of one episode", evaluate, ["logdir={run}", "episodes=1", "probe=true"],
     "probe=true fits on some episodes and scores on others: episodes must be 2 or more, not 1", None),
    ("evaluate unknown key", evaluate, ["logdir={run}", "episode=3"],
     "unknown key 'episode'; valid keys: logdir", None),
    ("report not a run", report, ["logdir={root}", "out={root}/out"], "is not a run directory", None),
    ("report missing out", report, ["logdir={run}"], "give out=", None),
    ("report neither run nor sweep", report, ["out={root}/out"], "give logdir=<run directory> or sweep=",
     None),
    ("report not a sweep", report, ["sweep={root}", "out={root}/out"],
     "is neither a sweep folder (sweep.json: python -m dreamer.sweep) nor a folder of run reports", None),
    ("report filter without a sweep", report, ["logdir={run}", "agents=equidreamer", "out={root}/out"],
     "tasks= and agents= choose among a sweep's runs", None),
    ("report unknown agent in a sweep", report, ["sweep={root}", "agents=dreamer", "out={root}/out"],
     "unknown agent 'dreamer'; valid: equidreamer", None),
    ("sweep unknown agent", sweep, ["out={root}/sw", "agents=dreamer"], "valid: equidreamer", None),
    ("train resume on another encoder", train, ["logdir={run}", "steps=160"],
     "trained on the encoder with sha 0123456789ab, and the one built here", _other_encoder),
    ("report corrupt config.json", report, ["logdir={run}", "out={root}/out"],
     "is not valid JSON", _corrupt_config),
    ("pretrain unknown key", pretrain_encoder, ["task=cartpole_swingup", "epochs=3"],
     "unknown key 'epochs'; valid keys: task", None),
    ("pretrain no task", pretrain_encoder, ["frames=10"], "give task=", None),
    ("pretrain wrong type", pretrain_encoder, ["task=cartpole_swingup", "frames=many"],
     "frames must be int, got 'many'", None),
    ("audit unknown task", audit, ["task=cartpole"], "valid tasks:", None),
    ("audit zero samples", audit, ["task=cartpole_swingup", "samples=0"],
     "samples must be >= 1, got 0", None),
    ("train expert share above 1", train, ["task=block_pulling", "prefill_expert=1.5"],
     "prefill_expert is a share of episodes in [0, 1], got 1.5", None),
    ("train expert on a task without one", train, ["prefill_expert=0.5"],
     "prefill_expert needs a task with a scripted expert (block_pulling, block_pulling_pomdp", None),
    ("train exact symmetry off DMC", train, ["task=block_pulling", "exact_symmetry=true"],
     "exact_symmetry is an option of the DMC tasks, not of 'block_pulling'", None),
    ("ablate unknown arm", ablate, ["out={root}/ab", "arms=magic"], "valid arms: defaults", None),
    ("ablate reports with none", ablate, ["out={root}/ab", "reports={root}", "run=false"],
     "has metrics yet", None),
]
if not torch.cuda.is_available():
    CASES.append(("train cuda without cuda", train, ["device=cuda"],
                  "no CUDA device is available; use device=cpu", None))


@pytest.mark.parametrize("name, command, args, message, prepare", CASES, ids=[c[0] for c in CASES])
def test_malformed_input(name, command, args, message, prepare, existing, tmp_path, capsys):
    root = tmp_path
    run = root / "run"
    for path, data in _snapshot(existing).items():  # each case gets its own copy of the existing run
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_bytes(data)
    (root / "afile").write_text("not a folder")
    if prepare is not None:
        prepare(run)
    before = _snapshot(root)
    argv = [a.format(root=root, run=run) for a in args]
    if command is train and not any(a.startswith("logdir=") for a in argv):
        argv.append(f"logdir={root / 'new'}")
    if command is train:
        argv = [*TINY, *argv]
    capsys.readouterr()
    assert command.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert _snapshot(root) == before  # nothing written, nothing changed
    assert not (root / "new").exists()


def test_the_corpus_is_large_enough():
    assert len(CASES) >= 25
