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


@pytest.fixture(scope="session")
def poles_model():
    """CE152 with the thesis's pole-placement time-varying design (ncsgs generate --synthesis poles)."""
    from ncsgs.symbolic.spec import DesignSpec
    return Model(ce152(), DesignSpec(synthesis="poles"))


@pytest.fixture(scope="session")
def poles_lib(poles_model):
    """The generated C of ``poles_model`` (built in the content-keyed cache)."""
    from ncsgs.codegen.cache import generated_for
    from ncsgs.runtime import Library
    return Library("ce152", source_dir=generated_for(poles_model))
