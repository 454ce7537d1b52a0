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

torch.set_num_threads(min(2, torch.get_num_threads()))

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


def pytest_terminal_summary(terminalreporter):
    """How many non-identity group elements each property test checked its property at."""
    from strategies import CHECKED

    if CHECKED:
        terminalreporter.section("equivariance checked at non-identity group elements")
        for test, count in sorted(CHECKED.items()):
            terminalreporter.write_line(f"{count:6d}  {test}")
