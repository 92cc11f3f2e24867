"""Identification recovers the actuator's delay, natural frequency and damping."""

import numpy as np
import pytest

from panto_ros.commands.rig import excite_bag, read_record
from panto_ros.physics.rig import identify as ident
from panto_ros.physics.rig.actuator import Actuator
from panto_ros.physics.rig.config import ActuatorModel

#: The virtual actuator resolves the delay to its sub-step (a quarter of a sample).
DELAY_TOL = 0.26e-3


@pytest.mark.parametrize('delay, fn, zeta', [(0.005, 40.0, 0.7), (0.0023, 60.0, 0.45),
                                             (0.0, 100.0, 0.9)])
@pytest.mark.parametrize('signal', ['chirp', 'steps'])
def test_identify_virtual_actuator(delay, fn, zeta, signal):
    dt, sub = 1e-3, 4
    model = ActuatorModel(delay=delay, natural_hz=fn, damping=zeta, stroke=(-1, 1),
                          velocity_limit=5.0)
    act = Actuator(model, dt / sub)
    u = ident.chirp(dt, 3.0) if signal == 'chirp' else ident.steps(dt)
    y = np.empty(u.size)
    for k, uk in enumerate(u):
        y[k] = act.z
        act.command(k * dt, float(uk))
        for _ in range(sub):
            act.substep()
    fit = ident.identify(u, y, dt, max_delay=0.02)
    assert fit.delay == pytest.approx(delay, abs=DELAY_TOL)
    assert fit.natural_hz == pytest.approx(fn, rel=0.01)
    assert fit.damping == pytest.approx(zeta, abs=0.01)


@pytest.mark.parametrize('echo', [False, True])
def test_identify_from_a_virtual_rig_bag(tmp_path, rig, echo):
    # With the command echo (the joint 'wire_segment/command') the segment is still the
    # one joint of its own: no --joint needed.
    rig = rig.with_actuator(delay=0.0035, natural_hz=55.0, damping=0.6)
    excite_bag(tmp_path / 'bag', rig, signal='chirp', duration=3.0, echo=echo)
    u, y, dt = read_record(str(tmp_path / 'bag'))
    assert dt == pytest.approx(1e-3)
    fit = ident.identify(u, y, dt, max_delay=0.02)
    assert fit.delay == pytest.approx(0.0035, abs=DELAY_TOL)
    assert fit.natural_hz == pytest.approx(55.0, rel=0.01)
    assert fit.damping == pytest.approx(0.6, abs=0.01)


def test_identify_refuses_a_record_without_motion():
    with pytest.raises(ValueError, match='did not move'):
        ident.identify(np.zeros(200), np.zeros(200), 1e-3)
