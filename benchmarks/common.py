"""What every benchmark script shares: a description of the machine, and writing its report."""
from __future__ import annotations

import argparse
from pathlib import Path

from dreamer.provenance import machine  # noqa: F401 - shared with the training report


def write_report(text: str, path: Path) -> None:
    """Print the report and save it (with its date, machine and command inside) under results/."""
    print(text)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def arguments(doc: str, report: str, rounds: int, extra=None) -> argparse.Namespace:
    """The options every speed script takes (--rounds, --threads, --out) and those ``extra(parser)``
    adds, applied as training applies them (``dreamer.runtime.configure``: torch threads, glibc
    keeping freed memory), and seed 0."""
    import torch

    from dreamer.runtime import configure

    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=rounds)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / f"{report}.md")
    if extra is not None:
        extra(parser)
    args = parser.parse_args()
    configure(args.threads)
    torch.manual_seed(0)
    return args
