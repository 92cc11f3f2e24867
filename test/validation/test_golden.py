"""Every validation row's computed value is pinned in golden.json, deviations included.

A ``deviation`` row's status cannot catch a regression (it is a deviation whatever it
computes), so each row is compared with the value pinned when it was last reviewed.
Update the pins deliberately: ``panto validate --update-golden test/validation/golden.json``.
"""

from pathlib import Path

import pytest

from panto_ros.validation import Check, Row, all_cases, golden, judge

GOLDEN = Path(__file__).with_name('golden.json')
PINNED = golden.load(GOLDEN)


def _params():
    for case in all_cases():
        marks = [pytest.mark.slow] if case.slow else []
        yield pytest.param(case, id=case.name, marks=marks)


@pytest.mark.parametrize('case', list(_params()))
def test_rows_match_their_pinned_values(case, case_rows):
    rows = case_rows(case)
    assert rows
    moved = {r.case: golden.check_row(r, PINNED.get(r.case)) for r in rows}
    assert not {k: v for k, v in moved.items() if v}


@pytest.mark.slow
def test_the_pins_are_exactly_the_rows(case_rows):
    # a row renamed or dropped would otherwise leave its pin unchecked
    names = [r.case for case in all_cases() for r in case_rows(case)]
    assert len(names) == len(set(names))
    assert set(names) == set(PINNED)
    assert sum(v['status'] == 'deviation' for v in PINNED.values()) >= 63


def test_a_deviation_that_moves_is_caught():
    name, pin = next((k, v) for k, v in PINNED.items()
                     if v['status'] == 'deviation' and isinstance(v['computed'], float))
    row = Row(name, 0.0, pin['computed'] * (1 + 1e-4), '', 'deviation')
    assert 'moved from the pinned' in golden.check_row(row, pin)
    row.computed = pin['computed'] * (1 + 1e-9)
    assert golden.check_row(row, pin) == ''
    # the status still judges it a deviation: only the pin can tell
    assert judge(Check(name, 1.0, row.computed, rel_tol=1e-3, explained='x')).status \
        == 'deviation'


def test_compare_and_write_round_trip(tmp_path):
    rows = [Row('a/x', 1.0, 2.0, '1 %', 'reproduced'),
            Row('a/y', 'up', 'down', 'same', 'deviation', 'why'),
            Row('a/z', [1, 2], [1.5, 2.5], 'range', 'reproduced')]
    path = tmp_path / 'g.json'
    golden.write(path, rows, {'a/x': {'rel_tol': 0.1, 'abs_tol': 0.0}})
    pinned = golden.load(path)
    assert pinned['a/x']['rel_tol'] == 0.1 and pinned['a/y']['rel_tol'] == golden.REL_TOL
    assert golden.compare(rows, pinned) == {}
    rows[0].computed = 2.1                     # within the kept 10 %
    rows[2].computed = [1.5, 2.6]
    rows[1].status = 'reproduced'
    moved = golden.compare(rows[:2] + rows[2:], pinned)
    assert set(moved) == {'a/y', 'a/z'}
    assert 'status reproduced, pinned deviation' in moved['a/y']
    assert golden.compare(rows[:1], pinned, complete=False).keys() == set()
    assert golden.compare(rows[:1], pinned)['a/z'] == 'pinned, but not computed'
    with pytest.raises(ValueError, match='two validation rows'):
        golden.write(path, rows + rows[:1])


@pytest.mark.slow  # re-pinning needs every case, the slow ones included
def test_validate_command_checks_and_updates_the_pins(tmp_path, monkeypatch, capsys,
                                                      case_rows):
    import json

    from panto_ros import cli, validation
    # a pinned value nudged by 1e-4: the row passes its paper tolerance, not its pin
    data = json.loads(GOLDEN.read_text(encoding='utf-8'))
    data['rows']['ec160/omega2_1']['computed'] *= 1 + 1e-4
    nudged = tmp_path / 'nudged.json'
    nudged.write_text(json.dumps(data), encoding='utf-8')
    assert cli.main(['validate', 'ec160/modes', '--golden', str(nudged)]) == 1
    out = capsys.readouterr().out
    line = next(r for r in out.splitlines() if r.startswith('ec160/omega2_1'))
    assert 'failed' in line and 'golden: computed' in line
    assert cli.main(['validate', 'ec160/modes', '--golden', str(GOLDEN)]) == 0
    capsys.readouterr()
    # re-pinning takes every case (the session's rows stand in for a second full run)
    assert cli.main(['validate', 'ec160', '--update-golden', str(nudged)]) == 2
    monkeypatch.setattr(validation, 'run_case', case_rows)
    fresh = tmp_path / 'fresh.json'
    assert cli.main(['validate', '--update-golden', str(fresh)]) == 0
    assert golden.load(fresh) == PINNED
