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


@pytest.mark.parametrize('speed', [250, 300])
def test_the_moving_window_reproduces_the_fixed_line(speed, case_rows):
    # The bar for the realtime catenary: Fm within 0.5 %, s within 3 % of the
    # fixed-line FE. The window lets its waves out through absorbing ends and none would
    # come back from the real anchors before 420 m, so it is far closer (1e-6, see
    # test/physics/catenary/test_window.py).
    by = {c.name: c for c in CASES}
    fixed = {r.case.rsplit('/', 1)[1]: r.computed for r in case_rows(by[f'en50318/{speed}'])}
    window = {r.case.rsplit('/', 1)[1]: r.computed
              for r in case_rows(by[f'en50318_window/{speed}'])}
    assert window['fm'] == pytest.approx(fixed['fm'], rel=5e-3)
    assert window['s'] == pytest.approx(fixed['s'], rel=3e-2)
    for q in RANGES[speed]:
        assert window[q] == pytest.approx(fixed[q], rel=1e-4, abs=1e-6), q
