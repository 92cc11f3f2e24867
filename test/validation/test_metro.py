"""Every metro (paper 000) validation case is a test: no row may fail."""

import pytest

from panto_ros.validation.metro import CASES


def _params():
    for case in CASES:
        marks = [pytest.mark.slow] if case.slow else []
        yield pytest.param(case, id=case.name, marks=marks)


@pytest.mark.parametrize('case', list(_params()))
def test_case(case, case_rows):
    rows = case_rows(case)
    assert rows
    bad = [r for r in rows if r.status not in ('reproduced', 'deviation')]
    assert not bad, bad
    for r in rows:
        if r.status == 'deviation':
            assert r.note, r


def test_s_curve_within_ten_percent(case_rows):
    rows = case_rows(CASES[0])
    assert rows[0].status == 'reproduced'
    assert abs(rows[0].computed - 29.37) <= 2.937


def test_statics_coefficients_are_what_the_model_gives(case_rows):
    rows = {r.case.split(': ')[1]: r for r in case_rows(CASES[1])}
    # the faithful model misses the paper here; pin what it gives (NOTES.md ranges)
    assert 6700 <= rows['a1 (N)'].computed <= 7200
    assert 23.5 <= rows['a2 (-)'].computed <= 24.5
    assert -920 <= rows['a3 (N/m)'].computed <= -460
    assert all(rows[k].status == 'deviation' for k in ('a1 (N)', 'a2 (-)', 'a3 (N/m)'))
