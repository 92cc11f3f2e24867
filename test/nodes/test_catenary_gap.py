"""The catenary over a gap in the contact force: the last force held, the new one last.

A probe plays the pantograph (or the rig bridge) in lockstep: steps 0, 1 and 2, then
step 6, as a rig that skipped samples sends them. The line must hold step 2's force
over steps 3-5 and take step 6's force for step 6 alone: the wire it answers for step
6 equals the batch line stepped that way, and differs from the line that took step
6's force over the whole gap (a stalled rig's first sample after the gap can carry an
inertia error of hundreds of newtons: see ``CatenaryNode._advance_to``).

With two pantographs the rule is each pantograph's: pantograph 1 sends steps 4 and 6
while pantograph 2 is silent after step 2, then pantograph 2 sends step 6. Each
pantograph's last force is held over its missed steps and a sample drives its own step
on, never the steps before it, whichever order the samples arrive in (a pantograph ahead
of the other is the usual case in realtime: ``CatenaryNode._forces_at``).
"""

from __future__ import annotations

import subprocess

from geometry_msgs.msg import WrenchStamped
import pytest
from sensor_msgs.msg import JointState

from panto_ros.config import load_catenary
from panto_ros.nodes.common import LOCKSTEP_QOS, step_ns, to_stamp
from panto_ros.physics.simulation import CatenarySide

from .conftest import Output, wait_until
from .test_rig import node

V = 250.0 / 3.6
FORCES = {0: 120.0, 1: 130.0, 2: 140.0, 6: 500.0}
# Two pantographs (pantograph -> step -> force), 50 m apart, the leading one at 100 m.
START, SPACING = 100.0, 50.0
MULTI = ({0: 120.0, 1: 130.0, 2: 140.0, 4: 300.0, 6: 500.0},
         {0: 110.0, 1: 115.0, 2: 125.0, 6: 450.0})


def batch(hold_last: bool) -> float:
    line = CatenarySide(load_catenary('simple'), V, 1e-3, 0.0)
    line.start(FORCES[0])
    line.advance(FORCES[1])
    line.advance(FORCES[2])
    for _ in range(3):
        line.advance(FORCES[2] if hold_last else FORCES[6])
    return line.advance(FORCES[6])[0]


def test_a_gap_holds_the_last_force_and_the_new_one_is_its_own_step(probe):
    wires = {}

    def on_wire(m):
        wires[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = m.position[0]
    probe.node.create_subscription(JointState, 'wire/excitation', on_wire, LOCKSTEP_QOS)
    pub = probe.node.create_publisher(WrenchStamped, 'contact_force', LOCKSTEP_QOS)
    cat = node('catenary', 'mode:=lockstep', 'catenary:=simple', 'speed_kmh:=250.0')
    out = Output(cat)
    try:
        wait_until(lambda: pub.get_subscription_count() >= 1, 60,
                   "the catenary's contact_force reader", proc=cat)
        for n, f in FORCES.items():
            msg = WrenchStamped()
            msg.header.stamp = to_stamp(step_ns(n, 1000.0))
            msg.wrench.force.z = f
            pub.publish(msg)
            key = step_ns(n, 1000.0)
            wait_until(lambda k=key: k in wires, 30,
                       f'the wire state of step {n}', proc=cat)
    finally:
        _end(cat, out)
    got = wires[step_ns(6, 1000.0)]
    assert got == pytest.approx(batch(hold_last=True), rel=1e-9, abs=1e-12), out.text()
    assert abs(got - batch(hold_last=False)) > 1e-6, (got, batch(hold_last=False))


def held(samples: dict, k: int) -> float:
    """Return the force of the newest of ``samples`` up to step ``k`` (a zero-order hold)."""
    return samples[max(n for n in samples if n <= k)]


def batch_multi(rule) -> list[float]:
    """Both wires at step 6 of the batch line stepped with ``rule(samples, k)``."""
    line = CatenarySide(load_catenary('simple'), V, 1e-3, START, [0.0, -SPACING])
    line.start_multi([p[0] for p in MULTI])
    for k in range(1, 7):
        wires = line.advance_multi([rule(p, k) for p in MULTI])
    return [z for z, _ in wires]


def test_two_pantographs_each_hold_their_last_force_over_a_gap(probe):
    wires = ({}, {})
    pubs = []
    subs = []
    for i in range(2):
        ns = f'pantograph_{i + 1}/'

        def on_wire(m, i=i):
            wires[i][m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = m.position[0]
        subs.append(probe.node.create_subscription(JointState, ns + 'wire/excitation',
                                                   on_wire, LOCKSTEP_QOS))
        pubs.append(probe.node.create_publisher(WrenchStamped, ns + 'contact_force',
                                                LOCKSTEP_QOS))
    cat = node('catenary', 'mode:=lockstep', 'catenary:=simple', 'speed_kmh:=250.0',
               'pantographs:=2', f'spacing:={SPACING}', f'start_position:={START}')
    out = Output(cat)

    def send(i, n):
        msg = WrenchStamped()
        msg.header.stamp = to_stamp(step_ns(n, 1000.0))
        msg.wrench.force.z = MULTI[i][n]
        pubs[i].publish(msg)

    def answered(n):
        key = step_ns(n, 1000.0)
        wait_until(lambda: all(key in w for w in wires), 30,
                   f'both wire states of step {n}', proc=cat)
    try:
        # Both ends matched (a reader drops what comes before it matched the writer).
        wait_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs) and
                   all(s.get_publisher_count() >= 1 for s in subs), 60,
                   "the catenary's readers and writers", proc=cat)
        for n in (0, 1, 2):
            send(0, n)
            send(1, n)
            answered(n)
        send(0, 4)
        send(0, 6)
        send(1, 6)
        answered(6)
    finally:
        _end(cat, out)
    got = [w[step_ns(6, 1000.0)] for w in wires]
    want = batch_multi(held)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-12), out.text()
    # The rule before, the newest forces over the whole gap (samples in the order sent):
    # another line.
    newest = batch_multi(lambda p, k: p[max(p)] if k > 2 else p[k])
    assert all(abs(a - b) > 1e-6 for a, b in zip(want, newest)), (want, newest)


def _end(cat: subprocess.Popen, out: Output) -> None:
    """Stop the catenary node (SIGTERM, then SIGKILL) and take the rest of its output."""
    cat.terminate()
    try:
        cat.wait(timeout=20)
    except subprocess.TimeoutExpired:
        cat.kill()
    out.join()
