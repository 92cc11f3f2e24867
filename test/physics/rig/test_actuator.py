"""Actuator and load-cell models of the virtual rig."""

import numpy as np
import pytest

from panto_ros.physics.rig.actuator import Actuator, LoadCell
from panto_ros.physics.rig.config import ActuatorModel, LoadCellModel
from panto_ros.physics.rig.identify import response


def drive(act, u, dt, substeps):
    y = np.empty(u.size)
    for k, uk in enumerate(u):
        y[k] = act.z
        act.command(k * dt, float(uk))
        for _ in range(substeps):
            act.substep()
    return y


@pytest.mark.parametrize('delay', [0.0, 0.002, 0.00475])
def test_actuator_is_the_delayed_second_order_system(delay):
    dt, sub = 1e-3, 4
    model = ActuatorModel(delay=delay, natural_hz=40.0, damping=0.7, stroke=(-1.0, 1.0),
                          velocity_limit=10.0)
    u = np.concatenate([np.zeros(20), np.full(200, 0.01), np.zeros(200)])
    y = drive(Actuator(model, dt / sub), u, dt, sub)
    # The exact sampled response (modified z-transform) of the same model.
    ref = response(u, dt, delay, 40.0, 0.7, 0.0)
    assert np.max(np.abs(y - ref)) < 1e-9
    # The delay shows: nothing moves before it has passed.
    first = np.argmax(np.abs(y) > 1e-12)
    assert first == 20 + int(np.floor(delay / dt)) + 1


def test_velocity_and_stroke_saturate():
    dt, sub = 1e-3, 4
    model = ActuatorModel(delay=0.001, natural_hz=40.0, damping=0.7, stroke=(-0.05, 0.05),
                          velocity_limit=0.2)
    act = Actuator(model, dt / sub)
    vs, zs = [], []
    for k in range(400):
        act.command(k * dt, 1.0)  # far beyond the stroke
        for _ in range(sub):
            act.substep()
            vs.append(act.v)
            zs.append(act.z)
    assert max(abs(v) for v in vs) <= 0.2 + 1e-12
    assert max(zs) == pytest.approx(0.05)
    assert act.saturated > 0


def test_load_cell_offset_noise_and_lowpass():
    model = LoadCellModel(offset=12.0, noise_rms=0.5, cutoff_hz=500.0)
    cell = LoadCell(model, 2.5e-4, seed=3)
    cell.reset(0.0)
    for _ in range(400):  # 0.1 s of a 100 N step: settled (time constant 0.32 ms)
        cell.filter(100.0)
    samples = np.array([cell.sample() for _ in range(20000)])
    assert samples.mean() == pytest.approx(112.0, abs=0.02)
    assert samples.std() == pytest.approx(0.5, rel=0.03)
    cell.reset(0.0)
    cell.filter(100.0)
    # One sub-step of the first-order low-pass: 1 - exp(-2 pi 500 h).
    assert cell.y == pytest.approx(100.0 * (1 - np.exp(-2 * np.pi * 500 * 2.5e-4)))
