"""The catenary over a gap in the contact force: the last force held, the new one last.

A probe plays the pantograph (or the rig bridge) in lockstep: steps 0, 1 and 2, then
step 6, as a rig that skipped samples sends them. The line must hold step 2's force
over steps 3-5 and take step 6's force for step 6 alone: the wire it answers for step
6 equals the batch line stepped that way, and differs from the line that took step
6's force over the whole gap (a stalled rig's first sample after the gap can carry an
inertia error of hundreds of newtons: see ``CatenaryNode._advance_to``).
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
        cat.terminate()
        try:
            cat.wait(timeout=20)
        except subprocess.TimeoutExpired:
            cat.kill()
        out.join()
    got = wires[step_ns(6, 1000.0)]
    assert got == pytest.approx(batch(hold_last=True), rel=1e-9, abs=1e-12), out.text()
    assert abs(got - batch(hold_last=False)) > 1e-6, (got, batch(hold_last=False))
