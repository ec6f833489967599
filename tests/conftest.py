import numpy as np
import pytest

from prefevo.task import Task, paper_task


@pytest.fixture(scope="session")
def task() -> Task:
    return paper_task()


@pytest.fixture(scope="session")
def short_task() -> Task:
    """The paper's world with T = 200: enough to walk, fast enough for many tests."""
    return paper_task().model_copy(update={"steps": 200})


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


# engine-bound tests are skipped with a sentence under an engine their fixtures do not
# hold for (tests/engine_fixtures.py)
from engine_fixtures import pytest_configure, pytest_runtest_setup  # noqa: E402, F401
