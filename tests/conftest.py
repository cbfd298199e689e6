import os

import pytest

from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152, pendulum


def pytest_configure(config):
    """Compile into a temporary cache, never the user's ~/.cache (child processes inherit it)."""
    if "NCSGS_CACHE" not in os.environ:
        import tempfile
        os.environ["NCSGS_CACHE"] = tempfile.mkdtemp(prefix="ncsgs-test-cache-")


@pytest.fixture(scope="session")
def ce152_model():
    return Model(ce152())


@pytest.fixture(scope="session")
def pendulum_model():
    return Model(pendulum())
