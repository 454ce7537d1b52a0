"""What every benchmark script shares: a description of the machine, and writing its report."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from dreamer.provenance import code_version, machine

ENVS_ONLY = "none (environments only: no model computes here)"
TESTS_ONLY = "none (tests' verdicts, no timing)"


def provenance(*details: str, precision: str) -> str:
    """The line every report opens with: the machine (with ``details``: threads, torch, …), the
    precision its numbers were computed in, the commit and the command that wrote it, as this
    process was started."""
    command = " ".join([f"python benchmarks/{Path(sys.argv[0]).name}", *sys.argv[1:]])
    return (f"Machine: {machine(*details)}; precision {precision}. Code: {code_version()}. "
            f"Command: `{command}`")


def listed(text: str, valid, what: str) -> tuple[str, ...]:
    """A comma-separated option's items, each one of ``valid``; otherwise one error naming them."""
    chosen = tuple(k for k in text.split(",") if k)
    unknown = [k for k in chosen if k not in valid]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"unknown {what} {','.join(unknown) or text!r}; "
                                         f"valid: {', '.join(valid)}")
    return chosen


def torch_details() -> tuple[str, str]:
    """The threads and torch build a timing ran with."""
    import torch

    return f"{torch.get_num_threads()} threads", f"torch {torch.__version__}"


def write_report(text: str, path: Path) -> None:
    """Print the report and save it (with its date, machine and command inside) under results/."""
    print(text)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


BF16_NOT_TIMED = (
    "bfloat16 is not timed: this CPU has no native bf16 matrix product (neither `amx_bf16` nor "
    "`avx512_bf16`), so `precision=auto` trains in float32 here, and bf16 would run emulated (the "
    "dense layers of an update, forward+backward, took 18–46× their float32 time in emulated bf16 on a "
    "2-core AMD EPYC, 2026-12-17: `benchmarks/results/amd-epyc/equinn_speed-bf16.md`). `--bf16 always` "
    "times it anyway."
)


ROWS = 16384  # the rows of an update's products: batch 16 × length 64 × 16 imagination steps, or 1024 × 16


def product_rates(widths, dtype, rounds: int, pick) -> dict[int, float]:
    """FLOP/s of the dense product (ROWS × k) @ (k × k) in ``dtype`` per width k, ``rounds`` rounds
    taking every width in turn (so a shared VM's slow phase weighs on all alike), two warm-up products
    each; ``pick`` reduces a width's times: ``min`` for what the machine can do (a floor),
    ``statistics.median`` for its typical rate."""
    import torch

    operands = {k: (torch.randn(ROWS, k, dtype=dtype), torch.randn(k, k, dtype=dtype)) for k in widths}
    for x, w in operands.values():
        for _ in range(2):
            torch.nn.functional.linear(x, w)
    seconds = {k: [] for k in widths}
    for _ in range(rounds):
        for k, (x, w) in operands.items():
            t0 = time.perf_counter()
            torch.nn.functional.linear(x, w)
            seconds[k].append(time.perf_counter() - t0)
    return {k: 2 * ROWS * k * k / pick(s) for k, s in seconds.items()}


def precision_lines(args: argparse.Namespace) -> list[str]:
    """The report's paragraph saying why bfloat16 was not timed, where it was not."""
    return [] if len(args.precisions) > 1 else [BF16_NOT_TIMED, ""]


def arguments(doc: str, report: str, rounds: int, extra=None) -> argparse.Namespace:
    """The options every speed script takes (--rounds, --threads, --out, --bf16) and those
    ``extra(parser)`` adds, applied as training applies them (``dreamer.runtime.configure``: torch
    threads, glibc keeping freed memory), and seed 0. ``args.precisions``: float32, and bfloat16
    where the CPU multiplies natively in it (``--bf16 native``, the default) or always."""
    import torch

    from dreamer.runtime import configure, native_bfloat16

    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=rounds)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / f"{report}.md")
    parser.add_argument("--bf16", choices=["native", "always"], default="native",
                        help="time bfloat16 where the CPU multiplies natively in it (default) or always")
    if extra is not None:
        extra(parser)
    args = parser.parse_args()
    bf16 = args.bf16 == "always" or native_bfloat16(torch.device("cpu"))
    args.precisions = (torch.float32, torch.bfloat16) if bf16 else (torch.float32,)
    configure(args.threads)
    torch.manual_seed(0)
    return args
