"""The simulated pantograph's modelled stroke end (issue 9: it travelled 14.7 m)."""

import numpy as np
import pytest

from panto_ros.config import load_pantograph
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.simulation import PantographSide


@pytest.mark.parametrize('force', [-1000.0, 1000.0])
def test_a_sustained_command_stops_at_the_stroke_end(force):
    p = load_pantograph('en50318_reference')
    lo, hi = p.stroke_end[:2]
    side = PantographSide(p, PenaltyContact(), 1e-3)
    side.start(0.0, 0.0)
    frame = []
    for _ in range(5000):  # 5 s
        side.advance(10.0, 0.0, force)  # the wire far above: no contact
        frame.append(side.x[0])
    frame = np.array(frame)
    end = hi if force > 0 else lo
    # Without the stops the frame spring (50 N/m) would put it 20 m away.
    assert np.max(np.abs(frame)) < abs(end) + 0.05
    assert frame[-1] == pytest.approx(end + force / p.stroke_end[2], abs=0.01)


def test_the_stroke_end_changes_nothing_inside_the_stroke():
    from panto_ros.config import load_catenary
    from panto_ros.physics.pantograph.lumped import LumpedPantograph
    from panto_ros.physics.simulation import simulate
    p = load_pantograph('en50318_reference')
    free = LumpedPantograph(p.masses, p.stiffness, p.damping, p.static_force,
                            body_names=p.dof_names)
    a = simulate(p, load_catenary('simple'), speed=250 / 3.6, distance=100.0)
    b = simulate(free, load_catenary('simple'), speed=250 / 3.6, distance=100.0)
    assert np.array_equal(a.force, b.force)
