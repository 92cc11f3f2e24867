"""Each ec160_lagrange validation case is a test: none may fail."""

import math

import pytest

from panto_ros.validation.ec160_lagrange import CASES


@pytest.mark.parametrize('case', CASES, ids=[c.name for c in CASES])
def test_case(case, case_rows):
    rows = case_rows(case)
    assert rows
    for row in rows:
        assert row.status in ('reproduced', 'deviation'), (row.case, row.note)
        assert isinstance(row.computed, float) and math.isfinite(row.computed)


def test_forms_agree_to_1e6(case_rows):
    rows = case_rows(next(c for c in CASES if c.name == 'ec160_lagrange/lagrange_vs_kane'))
    assert all(r.status == 'reproduced' and r.computed < 1e-6 for r in rows)
