"""The bridge's compiled pantograph predictor equals the Python steps it replaces (issue 22).

The shadow line's compiled steps: test/physics/catenary/test_fem_realtime.py.
"""

import math

import numpy as np
import pytest

from panto_ros.config import load_pantograph
from panto_ros.physics.catenary import kernels
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.rig.actuator import Actuator
from panto_ros.physics.rig.compensation import PantographPredictor

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason='numba is not installed')


def test_compiled_pantograph_forces_equal_the_stepped_ones(rig):
    # The model predictor's pantograph over an 8-period horizon, the actuator under a
    # stream of held commands (a 10 Hz, 3 mm sweep), each sample compiled and in Python;
    # where the contact is lost within the horizon the compiled loop declines (None) and
    # forces() steps in Python.
    act = Actuator(rig.actuator, 2.5e-4, period=1e-3)
    act.reset(0.0)
    pp = PantographPredictor(load_pantograph('en50318_reference'), PenaltyContact(), 1e-3,
                             act, pin_head=True)
    assert pp._kernel
    worst, compiled, declined = 0.0, 0, 0
    for n in range(200):
        t = n * 1e-3
        for _ in range(4):
            act.substep()
        pp.observe(t, act.z, act.v, 120.0 + 20.0 * math.sin(2 * math.pi * 10.0 * t))
        act.command(t, 0.003 * math.sin(2 * math.pi * 10.0 * t))
        a = pp._compiled(8, 4)
        b = pp._stepped(8, 4)
        if a is None:
            declined += 1
            assert min(b) <= 0.0   # the contact was lost: nothing else declines
        else:
            compiled += 1
            worst = max(worst, float(np.max(np.abs(np.subtract(a, b)))))
        assert pp.forces(8) == (b if a is None else a)
    assert compiled > 150 and worst < 1e-9, (compiled, declined, worst)
