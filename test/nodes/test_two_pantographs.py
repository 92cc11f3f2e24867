"""Two pantographs on one line over real DDS: lockstep equals the batch simulator.

``panto run --pantographs 2 --spacing 200`` as it is planned (one pantograph_sim
and quality_monitor per pantograph under pantograph_i/, one catenary coupling both, the
recorder), on the FE line, whose contact points share one set of wires. The bag is the
probe: every stream of both pantographs is read back from it and compared with
``simulate(pantographs=[p, p], spacing=200)``; the report's ``pantographs`` list with the
monitors' figures.
"""

import math

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics import quality
from panto_ros.physics.simulation import simulate
from panto_ros.run.config import RunConfig
from panto_ros.run.outcome import run
from panto_ros.run.plan import plan_run

pytestmark = pytest.mark.slow


def _streams(bag, n_p):
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from panto_ros.bag.reader import BagReader

    def ns(stamp):
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    out = []
    with BagReader(bag) as reader:
        for i in range(1, n_p + 1):
            p = f'/pantograph_{i}/'
            force = [deserialize_message(m[3], WrenchStamped)
                     for m in reader.messages(p + 'contact_force')]
            wire = [deserialize_message(m[3], JointState)
                    for m in reader.messages(p + 'wire/excitation')]
            odom = [deserialize_message(m[3], Odometry)
                    for m in reader.messages(p + 'train/odometry')]
            out.append({
                'force': sorted((ns(m.header.stamp), m.wrench.force.z) for m in force),
                'wire': sorted((ns(m.header.stamp), m.position[0]) for m in wire),
                'odom': sorted((ns(m.header.stamp), m.pose.pose.position.x) for m in odom),
            })
        topics = set(reader.topics())
    return out, topics


@pytest.mark.acceptance  # 20-30 s; CI runs two pantographs through the launch file
def test_two_pantographs_lockstep_equals_batch(domain, tmp_path):
    speed_kmh, spacing, duration = 250.0, 200.0, 1.0
    cfg = RunConfig(mode='lockstep', catenary='en50318_reference', pantographs=2,
                    spacing=spacing, duration=duration, speed_kmh=speed_kmh,
                    bag=str(tmp_path / 'bag'), start_timeout=90.0)
    plan = plan_run(cfg, tmp_path / 'params')
    names = [s.name for s in plan.nodes]
    assert names == ['recorder', 'quality_monitor_1', 'quality_monitor_2', 'catenary',
                     'pantograph_sim_1', 'pantograph_sim_2']
    out = run(plan, echo=None, log=None, handle_signals=False, timeout=400)
    assert out.ok, (out.outcome, out.messages, {n: t[-6:] for n, t in out.tails.items()})

    n, dt, speed = plan.steps, 1e-3, speed_kmh / 3.6
    streams, topics = _streams(plan.bag, 2)
    # Nothing on the one-pantograph topics; each pantograph's own streams are there.
    assert '/contact_force' not in topics and '/wire/excitation' not in topics
    p = load_pantograph('en50318_reference')
    batch = simulate(None, load_catenary('en50318_reference'), speed=speed,
                     distance=n * speed * dt, dt=dt, pantographs=[p, load_pantograph(
                         'en50318_reference')], spacing=spacing)
    assert len(batch.pantographs) == 2
    steps = [round(i * 1e6) for i in range(n + 1)]
    # the bounds of test_lockstep.py's _check: the same code in the node processes
    for k, (rec, ref) in enumerate(zip(streams, batch.pantographs)):
        assert [t for t, _ in rec['force']] == steps, k
        assert [t for t, _ in rec['wire']] == steps, k
        assert [t for t, _ in rec['odom']] == steps[1:], k
        assert abs(rec['force'][0][1] - ref.initial_force) <= 1e-9
        force = np.array([f for _, f in rec['force'][1:]])
        assert np.max(np.abs(force - ref.force)) <= 1e-9, k
        wire = np.array([z for _, z in rec['wire'][1:]])
        assert np.max(np.abs(wire - ref.wire_z)) <= 1e-12, k
        pos = np.array([x for _, x in rec['odom']])
        assert np.max(np.abs(pos - ref.position)) <= 1e-9, k
    # The trailing pantograph is 200 m behind, and the two forces differ (one line,
    # two places on it): the coupling is not a copy.
    assert streams[1]['odom'][0][1] == pytest.approx(streams[0]['odom'][0][1] - spacing)
    assert np.max(np.abs(batch.pantographs[0].force - batch.pantographs[1].force)) > 0.1

    report = out.report
    assert [q['index'] for q in report['pantographs']] == [1, 2]
    assert [q['offset_m'] for q in report['pantographs']] == [0.0, -spacing]
    for k, q in enumerate(report['pantographs']):
        rec = streams[k]
        force = np.array([f for _, f in rec['force'][1:]])
        pos = np.array([x for _, x in rec['odom']])
        whole = quality.compute(force, pos, time=np.arange(1, n + 1) * dt)
        assert q['whole']['samples'] == n
        for key in ('fm', 's', 'min', 'max'):
            assert math.isclose(q['whole'][key], getattr(whole, key), rel_tol=1e-9,
                                abs_tol=1e-9), (k, key)
    assert report['whole'] == report['pantographs'][0]['whole']
    # 1 s from 0 m: the trailing pantograph never reaches the evaluated spans, so the
    # run is not judged, whatever the leading one's verdict.
    assert report['pantographs'][1]['verdict'] == 'no data'
    assert report['verdict'] == 'no data' and report['passed'] is False
    # Each monitor judged its pantograph on that pantograph_sim's own loop figures.
    for q in report['pantographs']:
        assert not [n for n in q['notes'] if 'loop figures' in n], q['notes']
    loops = out.loop_report['pantographs']
    assert [lp['steps'] for lp in loops] == [n, n]


def test_lockstep_past_the_end_of_the_line_equals_batch_on_the_repeated_line(domain,
                                                                             tmp_path):
    """A run longer than the configured 600 m: the spans repeat, section boundary crossed."""
    import json

    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from panto_ros.bag.reader import BagReader
    speed_kmh, x0, duration = 300.0, 560.0, 1.0  # 560 m -> 643 m: past 600 m
    cfg = RunConfig(mode='lockstep', catenary='simple', duration=duration,
                    speed_kmh=speed_kmh, start_position=x0, bag=str(tmp_path / 'bag'),
                    start_timeout=90.0)
    plan = plan_run(cfg, tmp_path / 'params')
    assert math.isinf(plan.line_length)
    out = run(plan, echo=None, log=None, handle_signals=False, timeout=300)
    assert out.ok, (out.outcome, out.messages, {n: t[-6:] for n, t in out.tails.items()})
    n, dt, speed = plan.steps, 1e-3, speed_kmh / 3.6
    with BagReader(plan.bag) as reader:
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        force = [deserialize_message(m[3], WrenchStamped).wrench.force.z
                 for m in reader.messages('/contact_force')]
        pos = [deserialize_message(m[3], Odometry).pose.pose.position.x
               for m in reader.messages('/train/odometry')]
        geo = [json.loads(deserialize_message(m[3], String).data)
               for m in reader.messages('/line/geometry')]
    line = load_catenary('simple', {'line.repeat': True})
    batch = simulate(load_pantograph('en50318_reference'), line, speed=speed,
                     distance=n * speed * dt, dt=dt, x0=x0)
    assert len(force) == n + 1 and len(pos) == n
    assert pos[-1] > 600.0 + 40.0  # well into the first repeated span
    assert np.max(np.abs(np.array(force[1:]) - batch.force)) <= 1e-9
    assert np.max(np.abs(np.array(pos) - batch.position)) <= 1e-9
    # The geometry of a line that never ends: its repeating section, standard JSON.
    assert geo[0]['endless'] is True and geo[0]['length'] is None
    assert geo[0]['period'] == pytest.approx(60.0)
    assert geo[0]['evaluation_window'][1] is None
    assert all(0.0 <= s <= 60.0 for s in geo[0]['supports'])
    assert out.report['whole']['samples'] == n
    # panto run prints the report of an open window.
    import io

    from panto_ros.commands.run import print_results
    text = io.StringIO()
    print_results(plan, out=text, loop=out.loop_report, report=out.report)
    assert 'evaluation (from 60 m on' in text.getvalue()
