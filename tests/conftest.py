import numpy as np
import pytest
from corridornav.analysis import load_gains
from corridornav.design import load_robot


@pytest.fixture(scope="session")
def paper():
    return load_gains("paper")


@pytest.fixture(scope="session")
def pioneer():
    return load_robot("pioneer-2dx")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
