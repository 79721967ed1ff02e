import functools
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=1)
def _rank_table():
    from splitsearch.screen.rank import rank_stage
    from splitsearch.design.space import enumerate_designs

    return rank_stage(enumerate_designs())


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root, so that tests do not depend on the working folder."""
    return REPO_ROOT


@pytest.fixture
def rank_table():
    """The rank stage over the whole two-PG space (computed once per test session; each test gets its own copy)."""
    return _rank_table().copy()


@pytest.fixture
def passing_codes(rank_table):
    return rank_table.loc[rank_table["passed"], "design"].tolist()

