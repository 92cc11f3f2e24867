"""A line with overlaps over real DDS in lockstep equals the batch simulator.

wire/excitation carries both contact wires (WIRE_SLOT_JOINTS), pantograph_sim presses
on each and publishes the sum, the catenary splits it again (overlap.split_force).
"""

import copy
import json

import numpy as np
import yaml

from panto_ros import config
from panto_ros.config import load_catenary, load_pantograph
from panto_ros.nodes.common import LOCKSTEP_QOS, WIRE_JOINT, WIRE_SLOT_JOINTS, stamp_ns
from panto_ros.physics.simulation import simulate
from panto_ros.run.config import RunConfig
from panto_ros.run.plan import LINE_REPORT, plan_run

from .conftest import PROBE_WAITS, run_to_the_probe


def small_overlap_line(path):
    """Write a small two-section line (30 m spans, 1 m elements), overlap at 120-210 m."""
    raw = config.load_raw('catenaries', 'en50318_overlap')
    p = raw['parameters']
    p.update(spans={'number': 7, 'length': 30.0}, mesh={'element_length': 1.0, 'band': 15.0},
             evaluation_spans=[1, 10])
    p['droppers']['positions'] = [3.0, 9.0, 15.0, 21.0, 27.0]
    p['line'] = {'repeat': False, 'sections': [{'name': 'A'}, {'name': 'B'}],
                 'overlap': p['line']['overlap']}
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def test_lockstep_over_an_overlap_equals_simulate(probe, tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    line_path = small_overlap_line(tmp_path / 'small_overlap.yaml')
    rec = {'force': [], 'wire': []}

    n = probe.node
    n.create_subscription(WrenchStamped, 'contact_force', lambda m: rec['force'].append(
        (stamp_ns(m.header.stamp), m.wrench.force.z)), LOCKSTEP_QOS)
    n.create_subscription(JointState, 'wire/excitation', lambda m: rec['wire'].append(
        (stamp_ns(m.header.stamp), list(m.name), list(m.position), list(m.effort))), LOCKSTEP_QOS)
    speed_kmh, x0 = 250.0, 90.0
    cfg = RunConfig(pantograph='en50318_reference', catenary=line_path, speed_kmh=speed_kmh,
                    mode='lockstep', duration=2.0, record=False, start_position=x0,
                    bag=str(tmp_path / 'bag'), start_timeout=60.0)
    # The probe listens to contact_force and wire/excitation: count it there.
    cfg.params = copy.deepcopy(PROBE_WAITS)
    plan = plan_run(cfg, tmp_path / 'params')
    run_to_the_probe(plan, rec)
    steps = plan.steps
    assert all(w[1] == [WIRE_JOINT, *WIRE_SLOT_JOINTS] for w in rec['wire'])

    speed = speed_kmh / 3.6
    batch = simulate(load_pantograph('en50318_reference'), load_catenary(line_path),
                     speed=speed, x0=x0, distance=steps * speed * 1e-3, dt=1e-3)
    assert batch.force.size == steps
    force = np.array([f for _, f in rec['force'][1:]])
    # The catenary recovers each wire's share from the sum: equal to rounding.
    assert np.max(np.abs(force - batch.force)) <= 1e-9
    wires = rec['wire'][1:]
    lower = np.array([w[2][0] for w in wires])
    assert np.max(np.abs(lower - batch.wire_z)) <= 1e-10
    heights = np.array([w[2][1:] for w in wires])
    np.testing.assert_allclose(heights, batch.wire_heights, rtol=0, atol=1e-10)
    shares = np.array([w[3][1:] for w in wires])
    np.testing.assert_allclose(shares, batch.wire_forces, rtol=0, atol=1e-8)
    np.testing.assert_allclose(shares.sum(axis=1), force, rtol=0, atol=1e-8)
    assert ((shares > 1.0).all(axis=1)).sum() >= 10     # the handover was crossed
    # ... with the node solving each next step's predictors ahead (Catenary.predict_ahead),
    # at every answer but the two where the chain changed (120 m reached, 210 m passed).
    line = json.loads((plan.bag / LINE_REPORT).read_text())
    assert line['ahead_n'] == steps + 1 - 2
    report = json.loads(plan.report_path.read_text())
    assert report['whole']['samples'] == steps
    # The monitor's analysis gives the indices in the overlap and the open spans.
    from panto_ros.physics import quality
    ev = batch.evaluation_window
    zones = quality.overlap_zones(batch.force, batch.position, [(120.0, 210.0)],
                                  time=batch.time, filter_hz=20.0, fs=1000.0, window=ev)
    got = report['analysis']['zones']
    # (the monitor's analysis also holds the t0 sample, at 90 m: one more open sample)
    assert got['overlap']['samples'] == zones['overlap'].samples > 100
    assert got['open']['samples'] == zones['open'].samples + 1
    for zone in ('overlap', 'open'):
        assert got[zone]['loss_events'] == zones[zone].loss_events
        assert abs(got[zone]['fm'] - zones[zone].fm) < 0.05
        assert abs(got[zone]['s'] - zones[zone].s) < 0.01 * zones[zone].s
