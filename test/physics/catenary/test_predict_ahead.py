"""The next step's predictor solved ahead, between ticks (Catenary.predict_ahead).

A node solves the force-free part of the next step once it has answered a tick, so the
pantograph waits only for the part the force enters. The runs must be the same to the
bit with and without it, on every line that does it: the finite FE line, its moving
window across shifts, the overlap line across its chain's changes, and several
pantographs on one FE line.
"""

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.simulation import CatenarySide, PantographSide

DT = 1e-3


def _run(line, ahead, steps, x0, speed=300 / 3.6, offsets=None):
    """Step the partitioned loop; return the forces, wire heights and predictions made."""
    pantos = [load_pantograph('en50318_reference') for _ in range(1 if offsets is None
                                                                      else len(offsets))]
    sides = []
    for p in pantos:
        p.set_speed(speed)
        sides.append(PantographSide(p, PenaltyContact(), DT))
    cat = CatenarySide(line, speed, DT, x0, offsets)
    wired = getattr(line, 'wire_slots', 1) > 1
    out, made = [], 0
    if wired:
        wires = cat.start_wires(sides[0].initial_force(0.0))
        sides[0].start_wires(wires)
    else:
        wires = cat.start_multi([s.initial_force(0.0) for s in sides])
        for s, w in zip(sides, wires):
            s.start(*w)
    for _ in range(steps):
        if wired:
            fw = sides[0].advance_wires(wires)
            wires = cat.advance_split(sum(fw), line.contact_stiffness)
            out.append([sum(fw)] + [w[0] if w else np.nan for w in wires])
        else:
            fs = [s.advance(*w) for s, w in zip(sides, wires)]
            wires = cat.advance_multi(fs)
            out.append(fs + [w[0] for w in wires])
        if ahead:
            made += cat.predict_ahead()
    return np.array(out), made


@pytest.mark.parametrize('name, overrides, x0, steps, changes', [
    ('en50318_reference', None, 30.0, 400, 0),
    # Across at least one shift of the window (60 m spans, 83 m/s: one every 720 steps).
    ('en50318_reference', {'line.repeat': True}, 3030.0, 900, 1),
    # From inside an overlap (0-180 m) into the open spans: the chain changes on the way.
    ('en50318_overlap', None, 150.0, 600, 1),
])
def test_a_step_solved_ahead_is_the_same_to_the_bit(name, overrides, x0, steps, changes):
    plain, _ = _run(load_catenary(name, overrides), False, steps, x0)
    ahead, made = _run(load_catenary(name, overrides), True, steps, x0)
    assert np.array_equal(plain, ahead, equal_nan=True)
    # Solved ahead at every step but a window's shift or a chain's change.
    assert made == steps - changes


def test_several_pantographs_solved_ahead_are_the_same_to_the_bit():
    line = 'en50318_reference'
    plain, _ = _run(load_catenary(line), False, 300, 100.0, offsets=[0.0, -40.0])
    ahead, made = _run(load_catenary(line), True, 300, 100.0, offsets=[0.0, -40.0])
    assert np.array_equal(plain, ahead)
    assert made == 300


def test_a_prediction_of_another_state_is_not_used():
    """A reset between the prediction and the step: the step solves its own."""
    line = load_catenary('en50318_reference')
    cat = CatenarySide(line, 300 / 3.6, DT, 30.0)
    cat.start(120.0)
    cat.advance(120.0)
    assert cat.predict_ahead()
    stale = line._ahead[4].copy()
    cat.start(150.0)          # the line settles again, under another force
    cat.advance(150.0)
    fresh = CatenarySide(load_catenary('en50318_reference'), 300 / 3.6, DT, 30.0)
    fresh.start(150.0)
    fresh.advance(150.0)
    assert np.array_equal(line.u, fresh.catenary.u)
    assert not np.array_equal(stale, line.u)


def test_the_simple_line_has_nothing_to_solve_ahead():
    cat = CatenarySide(load_catenary('simple'), 300 / 3.6, DT, 0.0)
    cat.start(120.0)
    assert cat.predict_ahead() is False
