"""Every validation row's computed value is pinned in golden.json, deviations included.

A ``deviation`` row's status cannot catch a regression (it is a deviation whatever it
computes), so each row is compared with the value pinned when it was last reviewed.
Update the pins deliberately: ``panto validate --update-golden test/validation/golden.json``.
"""

import math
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


def _moved_pins(path, pinned: dict) -> dict:
    """Return ``{case: why}`` for every pin of the file ``path`` that moved from ``pinned``.

    The values are judged as ``--golden`` judges a run, within each row's tolerance, not
    bit for bit: another CPU or BLAS kernel moves the long runs' results by round-off
    (issue 24: en50318_window/250/stat_max by 2e-14 relative; up to 6e-13 here against
    the committed pins, 2e-12 on OpenBLAS's Sandybridge kernel), and a re-pin on such a
    machine is the same pin. The rows and their tolerances must match exactly.
    """
    repinned = golden.load(path)
    rows = [Row(k, None, v['computed'], '', v['status']) for k, v in repinned.items()]
    moved = golden.compare(rows, pinned)
    moved.update({k: f'tolerances {v["rel_tol"]:g}, {v["abs_tol"]:g}, pinned '
                     f'{pinned[k]["rel_tol"]:g}, {pinned[k]["abs_tol"]:g}'
                  for k, v in repinned.items() if k in pinned
                  and (v['rel_tol'], v['abs_tol'])
                  != (pinned[k]['rel_tol'], pinned[k]['abs_tol'])})
    return moved


def _float_pins() -> dict:
    return {k: v for k, v in PINNED.items()
            if isinstance(v['computed'], float) and math.isfinite(v['computed'])}


def test_every_pin_takes_round_off_and_fails_a_change_of_1e_4():
    # 1e-12 relative, the round-off another CPU or BLAS kernel gives the long runs (see
    # _moved_pins; 2e-12 at most measured), and 1e-9 passes every pin. 1e-4 relative,
    # far below what a change of a model input moves, fails every pin above abs_tol /
    # 1e-4 = 1e-5. The pins below are round-off themselves (a constraint drift of 1e-10
    # m, Lagrange against Kane at 1e-14, a force residual of 4e-10 N that another BLAS
    # kernel moved by 15 %): abs_tol alone holds them, and twice abs_tol fails them.
    pins = _float_pins()
    assert len(pins) >= 190
    held_relatively = 0
    for name, pin in pins.items():
        g, tol = pin['computed'], pin['abs_tol']
        row = Row(name, 0.0, g, '', pin['status'])
        for rel in (1e-12, -1e-12, 1e-9):
            row.computed = g * (1 + rel)
            assert golden.check_row(row, pin) == '', (name, rel)
        for rel in (1e-4, -1e-4):
            row.computed = g * (1 + rel)
            why = golden.check_row(row, pin)
            assert bool(why) == (abs(g) * 1e-4 > tol), (name, rel, why)
        held_relatively += abs(g) * 1e-4 > tol
        row.computed = g + 2 * max(tol, pin['rel_tol'] * abs(g))
        assert 'moved from the pinned' in golden.check_row(row, pin), name
    assert held_relatively >= 160  # 171 of 191 today; the other 20 are round-off or 0.0


def test_a_whole_file_repinned_within_round_off_is_the_same_pins(tmp_path):
    # The comparison the full re-pin test makes, on the committed values moved by 1e-12
    # (passes) and one of them by 1e-4 (fails that row only).
    pins = _float_pins()
    rows = [Row(k, 0.0, v['computed'] * (1 + 1e-12) if k in pins else v['computed'], '',
                v['status']) for k, v in PINNED.items()]
    fresh = tmp_path / 'fresh.json'
    golden.write(fresh, rows, PINNED)
    assert _moved_pins(fresh, PINNED) == {}
    name = 'en50318_window/250/stat_max'
    next(r for r in rows if r.case == name).computed *= 1 + 1e-4
    golden.write(fresh, rows, PINNED)
    moved = _moved_pins(fresh, PINNED)
    assert list(moved) == [name] and 'moved from the pinned' in moved[name]
    # a tolerance that changed, a row gone: changes of the pins too
    first = rows[0].case
    golden.write(fresh, rows, {first: {'rel_tol': 1e-3}})
    assert _moved_pins(fresh, PINNED).keys() == {name, first}
    golden.write(fresh, rows[1:], PINNED)
    assert _moved_pins(fresh, PINNED) == {first: 'pinned, but not computed',
                                          name: moved[name]}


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
    assert _moved_pins(fresh, PINNED) == {}
    # the same comparison fails a pin that moved beyond its tolerance
    moved = _moved_pins(fresh, golden.load(nudged))
    assert list(moved) == ['ec160/omega2_1'], moved
