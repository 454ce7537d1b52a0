"""Does the exact-resume test catch a resume that forgets something? Each mutation deletes one
restore line of ``dreamer/checkpoint.py`` (the model, the optimisers, the torch or numpy random state),
runs ``tests/test_reliability.py::test_resume_at_an_episode_boundary_equals_the_uninterrupted_run``
and expects it to fail; the file is restored afterwards, whatever happens.

    python benchmarks/resume_mutations.py     # writes benchmarks/results/resume_mutations.md
"""
from __future__ import annotations

import datetime
import subprocess
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).parent))
from common import TESTS_ONLY, provenance, write_report  # noqa: E402 - needs the sys.path entry above

ROOT = Path(__file__).resolve().parents[1]
TEST = "tests/test_reliability.py::test_resume_at_an_episode_boundary_equals_the_uninterrupted_run"
RESTORES = {
    "model": '    agent.load_state_dict(ckpt["agent"])\n',
    "optimisers": ('    for name, opt in agent.optimizers().items():\n'
                   '        opt.load_state_dict(ckpt["optimizers"][name])\n'),
    "torch random state": '    torch.set_rng_state(ckpt["rng"]["torch"])\n',
    "numpy random state": '    rng.bit_generator.state = ckpt["rng"]["numpy"]\n',
}


def main() -> int:
    path = ROOT / "dreamer" / "checkpoint.py"
    original = path.read_text()
    lines = [f"# Resume mutations — {datetime.date.today().isoformat()}", "",
             f"{provenance(precision=TESTS_ONLY)}.",
             f"Each row deletes one restore line from `dreamer/checkpoint.py` and runs `{TEST}`.", "",
             "| restore line deleted | test | pytest says |", "|---|---|---|"]
    caught = 0
    try:
        for name, line in RESTORES.items():
            if line not in original:
                raise SystemExit(f"the restore line for {name} is not in {path}: update RESTORES")
            path.write_text(original.replace(line, "", 1))
            result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", TEST],
                                    capture_output=True, text=True, cwd=ROOT)
            caught += result.returncode != 0
            lines.append(f"| {name} | {'fails (caught)' if result.returncode else 'passes (missed)'} | "
                         f"{result.stdout.strip().splitlines()[-1]} |")
            print(lines[-1], flush=True)
    finally:
        path.write_text(original)
    lines += ["", f"{caught} of {len(RESTORES)} mutations caught."]
    write_report("\n".join(lines) + "\n", Path(__file__).parent / "results" / "resume_mutations.md")
    return 0 if caught == len(RESTORES) else 1


if __name__ == "__main__":
    sys.exit(main())
