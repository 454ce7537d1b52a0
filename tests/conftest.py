"""Hypothesis profiles. ``ci`` (the default) is deterministic with bounded examples; run
``pytest --hypothesis-profile=thorough`` for a longer randomised search."""
import os

import pytest
import torch
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, max_examples=30, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "thorough", max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# pytest-xdist runs the tests in several processes (pyproject's addopts); each computes on its share
# of the cores, since two processes with one OpenMP thread per core each spin-wait against each other.
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
torch.set_num_threads(max(1, min(2, (os.cpu_count() or 1) // _WORKERS)))

# The Fourier-basis product is chosen per machine by timing (equinn.fourier); the tests pin the
# choice, so that every run takes the same path: dense unless a test asks for the Fourier one with
# ``block_product("always")``.
import equinn.fourier  # noqa: E402

equinn.fourier.set_block_product("never")


@pytest.fixture
def block_product():
    """Set equinn's block-product mode for one test; the default ("never") comes back after it."""
    previous = equinn.fourier.set_block_product("never")
    yield equinn.fourier.set_block_product
    equinn.fourier.set_block_product(previous)


def pytest_sessionfinish(session):
    """On an xdist worker: hand the worker's equivariance counts to the controller."""
    from strategies import CHECKED

    if hasattr(session.config, "workeroutput"):
        session.config.workeroutput["checked"] = dict(CHECKED)


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """On the xdist controller: add up the counts of a worker that finished."""
    from strategies import CHECKED

    CHECKED.update(getattr(node, "workeroutput", {}).get("checked", {}))


def pytest_terminal_summary(terminalreporter):
    """How many non-identity group elements each property test checked its property at."""
    from strategies import CHECKED

    if CHECKED:
        terminalreporter.section("equivariance checked at non-identity group elements")
        for test, count in sorted(CHECKED.items()):
            terminalreporter.write_line(f"{count:6d}  {test}")
