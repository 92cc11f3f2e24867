"""Each core validation case is a test: no row may fail."""

import pytest

from panto_ros.validation import core


@pytest.mark.parametrize('case', core.CASES, ids=lambda c: c.name)
def test_case(case, case_rows):
    rows = case_rows(case)
    assert rows
    failed = [r for r in rows if r.status == 'failed']
    assert not failed, failed
    for r in rows:
        if r.status == 'deviation':
            assert r.note  # a deviation always carries its explanation


def test_160ec_rows_are_reproduced(case_rows):
    rows = [r for c in core.CASES if c.name.startswith('ec160') for r in case_rows(c)]
    assert len(rows) >= 17 and all(r.status == 'reproduced' for r in rows)
