"""Fixtures of the training tests."""

import pytest
from tiny_runs import reap_children


@pytest.fixture(autouse=True)
def _reap_children():
    """No run.py child outlives its test (tests/training/tiny_runs.py)."""
    yield
    reap_children()
