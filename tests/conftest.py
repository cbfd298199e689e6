import os

import pytest

from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152, pendulum


def pytest_configure(config):
    """Cache into build/test-cache of this checkout, never the user's ~/.cache (child
    processes inherit it).  Everything in it is keyed by content (the generated C by the
    plant, design and generator code, libraries by their source and flags, tables by the
    solver's inputs and code, certificates by the C, job and code), so a second run reuses
    what nothing has changed since, and a fresh clone starts empty; ``make clean`` drops it."""
    if "NCSGS_CACHE" not in os.environ:
        from pathlib import Path
        cache = Path(__file__).resolve().parents[1] / "build" / "test-cache"
        cache.mkdir(parents=True, exist_ok=True)
        os.environ["NCSGS_CACHE"] = str(cache)


@pytest.fixture(scope="session")
def ce152_model():
    return Model(ce152())


@pytest.fixture(scope="session")
def lib():
    """The shipped generated C of the CE152 (compiled once into the test cache)."""
    from ncsgs.runtime import Library
    return Library("ce152")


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
