"""rig_bridge and virtual_rig over real DDS (isolated domains).

The loop runs; the lockstep virtual rig equals the batch rig loop; each limit trips
and parks; the e-stop trips; wrong-order transitions and widening parameter calls are
refused; stale and NaN hardware samples trip.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
import yaml

from panto_ros.nodes.common import COMMAND_QOS, LATCHED_QOS, LOCKSTEP_QOS
from panto_ros.physics.rig.supervision import SHAPE_MARGIN

from .conftest import ROOT, Output, wait_until
from .test_rig_run import QUICK_RAMPS

V = 250 / 3.6


def rig_file(tmp_path: Path, name: str = 'rig', **changes) -> str:
    """Write the shipped virtual rig with changes ('section.key': value); return its path."""
    data = yaml.safe_load((ROOT / 'config' / 'rigs' / 'virtual.yaml').read_text())
    for key, value in changes.items():
        section, _, k = key.partition('.')
        data[section][k] = value
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


#: A quick, stable test rig: 1 ms / 60 Hz actuator, Taylor prediction, short tare; the
#: stale limit is 0.2 s because the test machine is shared (a 20 ms limit trips on a
#: scheduling hiccup there).
QUICK = {'actuator.delay': 0.001, 'actuator.natural_frequency': 60.0,
         'compensation.predictor': 'taylor', 'ramps.tare_samples': 100, 'limits.stale': 0.2,
         **{f'ramps.{k}': v for k, v in QUICK_RAMPS.items()}}


def node(name: str, *params: str) -> subprocess.Popen:
    args = [sys.executable, '-m', f'panto_ros.nodes.{name}', '--ros-args']
    for p in params:
        args += ['-p', p]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


@pytest.fixture
def procs():
    started = []

    def start(name, *params):
        p = node(name, *params)
        started.append((p, Output(p)))
        return started[-1]
    yield start
    for p, _ in started:
        if p.poll() is None:
            p.terminate()
    for p, out in started:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        out.join()


class Recorder:
    """Collect messages of one topic in the probe."""

    def __init__(self, probe, msg_type, topic, qos):
        self.items = []
        self.sub = probe.node.create_subscription(msg_type, topic, self.items.append, qos)


def call(probe, srv_type, name, request, timeout=20.0):
    client = probe.node.create_client(srv_type, name)
    wait_until(lambda: client.wait_for_service(timeout_sec=0.1), timeout, f'service {name}')
    fut = client.call_async(request)
    wait_until(fut.done, timeout, f'answer of {name}')
    return fut.result()


def transition(probe, label):
    req = ChangeState.Request()
    req.transition = Transition(label=label)
    return call(probe, ChangeState, '/rig_bridge/change_state', req).success


def statuses(rec):
    return [json.loads(m.data) for m in rec.items]


def assert_parked(commands, rig: dict, trip_index: int, dt: float):
    """After the trip: hold, then a move to park within the velocity limit, ending there.

    The moves run on the rig's clock carried on by the bridge's (its newest stamp plus the
    time since it came), so one command may cover a little more than one nominal period
    when the samples come late; the command shaper bounds every step by the envelope.
    """
    after = [c.data[0] for c in commands[trip_index:]]
    park, v = rig['ramps']['park'], rig['limits']['velocity']
    assert after[-1] == pytest.approx(park, abs=1e-9), after[-5:]
    steps = np.abs(np.diff(after)) / dt
    assert steps.max() <= SHAPE_MARGIN * v * 1.0001, steps.max()


# --- the loop ------------------------------------------------------------------------

#: The realtime loop through three Python processes on the shared test machine misses
#: the rig's next tick by milliseconds, in bursts, and a process can stall for most of a
#: second (678 ms seen at a load of 7 on 2 cores; the loop then catches up in a jolt): a
#: light, fast rig and an envelope wide enough for those jolts close it there (the
#: limits themselves are tested on a fake rig below).
REALTIME = {**QUICK, 'actuator.delay': 0.0005, 'actuator.natural_frequency': 100.0,
            'segment.mass': 0.2, 'compensation.predictor': 'none', 'limits.stale': 2.0,
            'limits.acceleration': 5000.0, 'limits.velocity': 0.95,
            'limits.contact_loss_time': 1.0}


def test_virtual_rig_loop_runs(domain, probe, procs, tmp_path):
    rig = rig_file(tmp_path, **REALTIME)
    report = tmp_path / 'bridge.json'
    forces = Recorder(probe, WrenchStamped, 'contact_force', qos_profile_sensor_data)
    _, vr_out = procs('virtual_rig', f'rig:={rig}')
    procs('catenary', 'catenary:=simple', 'speed_kmh:=250.0', 'speed_ramp_m:=50.0')
    bridge, out = procs('rig_bridge', f'rig:={rig}', 'autostart:=true', 'duration_s:=3.0',
                        'exit_when_parked:=true', 'exit_on_trip:=true',
                        f'report_path:={report}')
    bridge.wait(timeout=180)
    rep = json.loads(report.read_text())
    # This VM stalls even a SCHED_FIFO thread for 40-120 ms at times
    # (bench/bench_latency.py), and the test's rig lets a stale sample through for 2 s,
    # so such a stall opens the loop; the bridge's report says when the computer stalled
    # it (its supervisor's longest gap, the oldest sample it took). A run that a stall
    # tripped tripped safely (the envelope's own tests check that) but says nothing of
    # the loop: it is skipped, naming the stall.
    stalled_ms = max([*rep['max_supervise_gap_ms'].values(),
                      *rep['max_sample_age_ms'].values(), 0.0])
    if rep['tripped'] and stalled_ms > 20.0:
        trip = rep['trips'][0]
        pytest.skip(f'this computer stalled the realtime rig loop for {stalled_ms:.0f} ms '
                    f'and the envelope tripped ({trip["reason"]}; the bridge then: '
                    f'{trip.get("context")})')
    assert bridge.returncode == 0, out.text() + vr_out.text()
    assert rep['run_complete'] and not rep['tripped'], rep
    assert rep['tare_n'] == pytest.approx(12.0 - 0.2 * 9.80665, abs=0.2)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in forces.items]
    values = np.array([m.wrench.force.z for m in forces.items])
    assert max(stamps) == pytest.approx(3.0, abs=1e-6)
    assert len(values) > 2000  # best effort: a few may be lost
    assert 80.0 < values.mean() < 160.0, values.mean()
    # Contact holds throughout, unless the computer stalled the loop (above).
    if stalled_ms <= 20.0:
        assert values.min() > 20.0, (values.min(), stalled_ms)
    assert 'loop closed' in out.text()


@pytest.mark.parametrize('variant', ['taylor', 'model+accelerometer'])
def test_lockstep_virtual_rig_equals_batch(domain, probe, procs, tmp_path, variant):
    from panto_ros.config import load_catenary, load_pantograph, load_rig
    from panto_ros.physics.rig import loop
    changes = {**QUICK, 'load_cell.noise_rms': 0.0}
    bridge_args, batch_args = [], {}
    if variant != 'taylor':
        # The Smith predictor in the node (its models from parameters) and the segment
        # acceleration measured by an accelerometer on rig/segment/imu.
        changes.update({'compensation.predictor': 'model', 'segment.accelerometer': True})
        bridge_args = ['catenary:=simple', 'speed_kmh:=250.0', 'pantograph:=en50318_reference']
        batch_args = {'line_copy': load_catenary('simple'), 'measured_acceleration': True}
    rig = rig_file(tmp_path, **changes)
    steps = 400
    forces = Recorder(probe, WrenchStamped, 'contact_force', LOCKSTEP_QOS)
    procs('virtual_rig', f'rig:={rig}', 'mode:=lockstep')
    # The train speed ramps up over the rig's speed_ramp (50 m), as panto run sets it.
    procs('catenary', 'catenary:=simple', 'speed_kmh:=250.0', 'mode:=lockstep',
          f'speed_ramp_m:={load_rig(rig).speed_ramp}')
    bridge, out = procs('rig_bridge', f'rig:={rig}', 'mode:=lockstep', 'autostart:=true',
                        f'duration_s:={steps / 1000}', 'exit_when_parked:=true', *bridge_args)
    bridge.wait(timeout=120)
    assert bridge.returncode == 0, out.text()
    got = {}
    for m in forces.items:
        got[m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec] = m.wrench.force.z
    node_forces = np.array([got[round(n * 1e6)] for n in range(1, steps + 1)])
    batch = loop.session(load_pantograph('en50318_reference'), load_catenary('simple'),
                         load_rig(rig), speed=V, steps=steps, **batch_args)
    assert np.max(np.abs(node_forces - batch['force'])) < 1e-9 * 120.0
    assert got[0] == pytest.approx(batch['t0_force'], abs=1e-9)
    if variant != 'taylor':
        # The measured acceleration changes the estimate: the two variants differ.
        estimated = loop.session(load_pantograph('en50318_reference'),
                                 load_catenary('simple'), load_rig(rig), speed=V,
                                 steps=steps, line_copy=load_catenary('simple'))
        assert np.max(np.abs(estimated['force'] - batch['force'])) > 1e-3


# --- envelope over a fake rig (the probe plays the hardware) --------------------------

class FakeRig:
    """Ideal actuator (position = command) and a load cell at its tare, at 500 Hz."""

    def __init__(self, probe, rig: dict, rate=500.0):
        self.node = probe.node
        self.rate = rate
        self.z = rig['ramps']['park']
        self.v = 0.0
        self.reading = rig['load_cell']['offset'] - rig['segment']['mass'] * 9.80665
        self.commands = []
        self.inject = {}
        self.pause_state = False
        self.pub_state = self.node.create_publisher(JointState, 'rig/actuator/state',
                                                    qos_profile_sensor_data)
        self.pub_cell = self.node.create_publisher(WrenchStamped, 'rig/load_cell',
                                                   qos_profile_sensor_data)
        self.node.create_subscription(Float64MultiArray, 'rig/actuator/command',
                                      self._on_cmd, COMMAND_QOS)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_cmd(self, msg):
        self.commands.append(msg)
        z = msg.data[0]
        self.v = (z - self.z) * self.rate
        self.z = z

    def _run(self):
        k = 0
        while not self._stop.is_set():
            k += 1
            stamp = self.node.get_clock().now().to_msg()
            stamp.sec, stamp.nanosec = divmod(k * 2_000_000, 10 ** 9)
            inj = self.inject
            if not self.pause_state:
                st = JointState(name=['wire_segment'], position=[inj.get('z', self.z)],
                                velocity=[inj.get('v', self.v)])
                st.header.stamp = stamp
                self.pub_state.publish(st)
            c = WrenchStamped()
            c.header.stamp = stamp
            c.wrench.force.z = inj.get('reading', self.reading)
            self.pub_cell.publish(c)
            time.sleep(1.0 / self.rate)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)


@pytest.fixture
def fake_bridge(domain, probe, procs, tmp_path):
    """rig_bridge configured against the fake rig, waiting in ``inactive``."""
    # No segment mass: the fake's actuator is ideal (position = command), which no
    # second-order actuator model matches, so an inertia estimate would read forces.
    # Parked at the shipped 150 mm: the positions injected below are around it.
    path = rig_file(tmp_path, 'fake', **{**QUICK, 'segment.mass': 0.0, 'ramps.park': 0.15})
    rig = yaml.safe_load(Path(path).read_text())
    status = Recorder(probe, String, 'rig/status', LATCHED_QOS)
    fake = FakeRig(probe, rig)
    bridge, out = procs('rig_bridge', f'rig:={path}', 'rate_hz:=500.0', 'predictor:=none')
    wait_until(lambda: fake.pub_cell.get_subscription_count() >= 1, 30, 'the bridge')
    assert transition(probe, 'configure')
    wait_until(lambda: any(s['phase'] == 'inactive' for s in statuses(status)), 30,
               lambda: 'the tare: ' + out.text())
    yield probe, fake, status, rig, out, bridge
    fake.close()


def wait_trip(status, out, code):
    wait_until(lambda: any(s['trip'] for s in statuses(status)), 20,
               lambda: 'a trip: ' + out.text())
    trip = next(s['trip'] for s in statuses(status) if s['trip'])
    assert trip['code'] == code, trip
    return trip


@pytest.mark.parametrize('inject, code', [
    ({'z': 0.1505}, None),               # inside every limit: no trip
    ({'z': 0.21}, 'stroke'),
    ({'v': 0.85}, 'velocity'),
    ({'z': 0.16}, 'velocity'),           # 10 mm in one 2 ms sample: 5 m/s
    ({'v': 0.7}, 'acceleration'),        # 0.7 m/s in one sample: 350 m/s^2
    ({'reading': 400.0}, 'force'),
    ({'reading': float('nan')}, 'nan_input'),
    ({'v': float('inf')}, 'nan_input'),
])
def test_each_limit_trips_and_parks(fake_bridge, inject, code):
    probe, fake, status, rig, out, bridge = fake_bridge
    n_before = len(fake.commands)
    fake.inject = inject
    if code is None:
        time.sleep(0.3)  # a no-trip check has no condition to wait for
        assert not any(s['trip'] for s in statuses(status)), out.text()
        return
    trip = wait_trip(status, out, code)
    assert trip['reason']
    fake.inject = {}
    park = rig['ramps']['park']
    # The park ramp ends on park exactly: wait for that, not for nearly there.
    wait_until(lambda: fake.commands
               and fake.commands[-1].data[0] == pytest.approx(park, abs=1e-9), 20, 'park')
    assert_parked(fake.commands, rig, n_before, 1 / 500)
    assert f'TRIP {code}' in out.text()


def test_trip_during_a_move_holds_then_parks(fake_bridge):
    probe, fake, status, rig, out, bridge = fake_bridge
    assert transition(probe, 'activate')
    wait_until(lambda: len(fake.commands) > 200 and fake.commands[-1].data[0] < 0.14, 20,
               'the approach')
    diags = []
    probe.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    n = len(fake.commands)
    r = call(probe, Trigger, '/rig/estop', Trigger.Request())
    assert r.success and 'e-stop' in r.message
    wait_trip(status, out, 'estop')
    held = next(s['command_m'] for s in statuses(status) if s['trip'])
    park = rig['ramps']['park']
    wait_until(lambda: fake.commands[-1].data[0] == pytest.approx(park, abs=1e-9), 20, 'park')
    after = [c.data[0] for c in fake.commands[n:]]
    first = after.index(held)
    hold_samples = int(rig['ramps']['hold_time'] * 500)
    assert after[first:first + hold_samples - 1] == [held] * (hold_samples - 1)
    assert after[first + hold_samples + 5] > held  # then on the way up to park
    assert_parked(fake.commands, rig, n, 1 / 500)
    wait_until(lambda: any(d.status[0].level == DiagnosticStatus.ERROR
                           and 'e-stop' in d.status[0].message for d in diags
                           if d.status and 'rig_bridge' in d.status[0].name),
               10, 'an ERROR diagnostic with the reason')
    # Tripped: activation is refused until cleaned up and configured again.
    assert not transition(probe, 'activate')


def test_stale_state_trips(fake_bridge):
    probe, fake, status, rig, out, bridge = fake_bridge
    fake.pause_state = True
    trip = wait_trip(status, out, 'stale')
    assert 'actuator state' in trip['reason']


# --- lifecycle and parameters ---------------------------------------------------------

def test_wrong_order_transitions_are_refused(domain, probe, procs, tmp_path):
    path = rig_file(tmp_path, 'order', **{**QUICK, 'ramps.tare_samples': 5000})
    rig = yaml.safe_load(Path(path).read_text())
    status = Recorder(probe, String, 'rig/status', LATCHED_QOS)
    fake = FakeRig(probe, rig)
    try:
        bridge, out = procs('rig_bridge', f'rig:={path}', 'rate_hz:=500.0',
                            'predictor:=none')
        wait_until(lambda: fake.pub_cell.get_subscription_count() >= 1, 30, 'the bridge')
        assert not transition(probe, 'activate')
        wait_until(lambda: any('refused' in s['message'] and 'configure first' in s['message']
                               for s in statuses(status)), 10, lambda: out.text())
        assert not transition(probe, 'deactivate')
        assert transition(probe, 'configure')
        # The tare takes 10 s here: activation is refused until it is done.
        assert not transition(probe, 'activate')
        wait_until(lambda: any('tare is not done' in s['message'] for s in statuses(status)),
                   10, lambda: out.text())
        assert not transition(probe, 'configure')
        assert bridge.poll() is None, out.text()
    finally:
        fake.close()


def test_limits_cannot_be_widened(domain, probe, procs, tmp_path):
    path = rig_file(tmp_path, **QUICK)
    procs('rig_bridge', f'rig:={path}')
    req = SetParameters.Request()
    req.parameters = [Parameter(name='limits.force_max', value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=1e6))]
    res = call(probe, SetParameters, '/rig_bridge/set_parameters', req)
    assert not res.results[0].successful
    assert 'read-only' in res.results[0].reason
    got = call(probe, GetParameters, '/rig_bridge/get_parameters',
               GetParameters.Request(names=['limits.force_max', 'limits.stale_s']))
    assert got.values[0].double_value == 350.0
    assert got.values[1].double_value == 0.2
