"""Each validation case runs once per test session; every test reads its rows here."""

import pytest

from panto_ros.validation import run_case


@pytest.fixture(scope='session')
def case_rows():
    """Return ``rows(case)``: the rows of a validation case, computed on first use."""
    cache = {}

    def rows(case):
        if case.name not in cache:
            cache[case.name] = run_case(case)
        return cache[case.name]
    return rows
