"""The EN 50318 reference case: every row inside the standard's range."""

import pytest

from panto_ros.validation.en50318 import CASES, RANGES


@pytest.mark.parametrize('case', CASES, ids=[c.name for c in CASES])
def test_en50318_case(case, case_rows):
    rows = case_rows(case)
    speed = int(case.name.split('/')[1])
    assert [r.case for r in rows] == [f'{case.name}/{q}' for q in RANGES[speed]]
    bad = [(r.case, r.computed, r.reference, r.note) for r in rows if r.status != 'reproduced']
    assert not bad


def test_rows_have_the_validate_json_form():
    from panto_ros.validation import Check, judge
    row = judge(Check('en50318/300/s', RANGES[300]['s'], 41.0))
    assert row.status == 'failed' and row.reference == [32.0, 40.0]
