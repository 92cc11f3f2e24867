"""Each hs_modal validation case is a test: none may fail, deviations must say why."""

import math

import pytest

from panto_ros.validation.hs_modal import CASES, limit


@pytest.mark.parametrize('case', CASES, ids=[c.name for c in CASES])
def test_case(case, case_rows):
    rows = case_rows(case)
    assert rows
    for row in rows:
        assert row.status in ('reproduced', 'deviation'), (row.case, row.note)
        if row.status == 'deviation':
            assert row.note
        assert isinstance(row.computed, float) and math.isfinite(row.computed)


def test_table7_and_contact_spring_reproduced(case_rows):
    for name in ('hs_modal/table7', 'hs_modal/contact_spring'):
        rows = case_rows(next(c for c in CASES if c.name == name))
        assert all(r.status == 'reproduced' for r in rows), name


def test_limit_formula():
    assert limit(400.0) == pytest.approx(0.00097 * 160000 + 70)
