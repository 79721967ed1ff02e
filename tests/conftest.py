import functools

import pytest


@functools.lru_cache(maxsize=1)
def _rank_table():
    from splitsearch.screen.rank import rank_stage
    from splitsearch.design.space import enumerate_designs

    return rank_stage(enumerate_designs())


@pytest.fixture(scope="session")
def rank_table():
    """The rank stage over the whole two-PG space (computed once per test session)."""
    return _rank_table().copy()


@pytest.fixture(scope="session")
def passing_codes(rank_table):
    return rank_table.loc[rank_table["passed"], "design"].tolist()
