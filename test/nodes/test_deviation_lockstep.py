"""A line as built (a geometry deviation) over real DDS in lockstep equals the batch.

``panto run --deviation psd_5mm --seed 3`` on the EN 50318 FE line: the plan gives the
catenary node the deviation and seed, the node loads the line as built
(``load_catenary(..., deviation=..., seed=...)``) and steps it whole; every contact
force equals ``simulate`` on the same deviated line, and differs from the ideal line's.
"""

import copy
import json

import numpy as np

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.nodes.common import LOCKSTEP_QOS, stamp_ns
from panto_ros.physics.simulation import simulate
from panto_ros.run.config import RunConfig
from panto_ros.run.plan import LINE_REPORT, plan_run

from .conftest import PROBE_WAITS, run_to_the_probe

LINE, DEVIATION, SEED = 'en50318_reference', 'psd_5mm', 3


def _listen(probe) -> dict:
    """Record the contact forces and the lower wire's heights the probe receives."""
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    rec = {'force': [], 'wire': []}
    n = probe.node
    n.create_subscription(WrenchStamped, 'contact_force', lambda m: rec['force'].append(
        (stamp_ns(m.header.stamp), m.wrench.force.z)), LOCKSTEP_QOS)
    n.create_subscription(JointState, 'wire/excitation', lambda m: rec['wire'].append(
        (stamp_ns(m.header.stamp), m.position[0])), LOCKSTEP_QOS)
    return rec


def _plan(tmp_path, speed_kmh: float, **run):
    """Plan a lockstep run of the line as built (DEVIATION, SEED), not recorded."""
    cfg = RunConfig(pantograph='en50318_reference', catenary=LINE, deviation=DEVIATION,
                    seed=SEED, speed_kmh=speed_kmh, mode='lockstep', record=False,
                    bag=str(tmp_path / 'bag'), start_timeout=60.0, **run)
    # The probe listens to contact_force and wire/excitation: count it there.
    cfg.params = copy.deepcopy(PROBE_WAITS)
    return plan_run(cfg, tmp_path / 'params')


def test_lockstep_on_a_deviated_line_equals_simulate(probe, tmp_path):
    rec = _listen(probe)
    speed_kmh = 250.0
    plan = _plan(tmp_path, speed_kmh, duration=1.0)
    cat = plan.node('catenary').parameters
    assert (cat['deviation'], cat['seed']) == (DEVIATION, SEED)
    assert 'line_overrides' not in cat
    run_to_the_probe(plan, rec)
    steps = plan.steps
    assert [t for t, _ in rec['wire']] == [round(i * 1e6) for i in range(steps + 1)]

    speed, dt = speed_kmh / 3.6, 1e-3
    pantograph = load_pantograph('en50318_reference')
    built = simulate(pantograph, load_catenary(LINE, deviation=DEVIATION, seed=SEED),
                     speed=speed, distance=steps * speed * dt, dt=dt)
    assert built.force.size == steps
    force = np.array([f for _, f in rec['force'][1:]])
    # The bounds of test_lockstep.py's _check: the batch's code in the node processes.
    assert abs(rec['force'][0][1] - built.initial_force) <= 1e-9
    assert np.max(np.abs(force - built.force)) <= 1e-9
    wire = np.array([z for _, z in rec['wire'][1:]])
    assert np.max(np.abs(wire - built.wire_z)) <= 1e-10
    # Not the ideal line: the deviation reached the node (measured: 27 N apart here).
    ideal = simulate(load_pantograph('en50318_reference'), load_catenary(LINE), speed=speed,
                     distance=steps * speed * dt, dt=dt)
    assert np.max(np.abs(force - ideal.force)) > 5.0
    assert np.max(np.abs(wire - ideal.wire_z)) > 1e-3
    # The node solved each next step's predictor ahead (Catenary.predict_ahead), from the
    # t0 answer's on: the equality above holds with it.
    line = json.loads((plan.bag / LINE_REPORT).read_text())
    assert line['ahead_n'] == steps + 1


def test_lockstep_past_the_end_of_a_deviated_line_repeats_it_as_built(probe, tmp_path):
    """Past the finite line's end, lockstep runs its spans repeated, each window as built."""
    rec = _listen(probe)
    speed_kmh, x0 = 250.0, 540.0
    plan = _plan(tmp_path, speed_kmh, duration=1.2, start_position=x0)
    cat = plan.node('catenary').parameters
    assert cat['line_overrides'] == ['line.repeat=true']
    run_to_the_probe(plan, rec)
    steps = plan.steps
    speed, dt = speed_kmh / 3.6, 1e-3
    assert x0 + steps * speed * dt > 600.0 + 20.0   # well past the end of the 600 m line
    built = simulate(load_pantograph('en50318_reference'),
                     load_catenary(LINE, {'line.repeat': True}, deviation=DEVIATION,
                                   seed=SEED),
                     speed=speed, x0=x0, distance=steps * speed * dt, dt=dt)
    force = np.array([f for _, f in rec['force'][1:]])
    assert force.size == built.force.size == steps
    assert np.max(np.abs(force - built.force)) <= 1e-9
    ideal = simulate(load_pantograph('en50318_reference'),
                     load_catenary(LINE, {'line.repeat': True}), speed=speed, x0=x0,
                     distance=steps * speed * dt, dt=dt)
    assert np.max(np.abs(force - ideal.force)) > 5.0
