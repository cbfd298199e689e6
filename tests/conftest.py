import pytest

from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152, pendulum


@pytest.fixture(scope="session")
def ce152_model():
    return Model(ce152())


@pytest.fixture(scope="session")
def pendulum_model():
    return Model(pendulum())
