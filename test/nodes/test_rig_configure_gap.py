"""rig_bridge's configure is not a silence of the rig.

Configure runs in the bridge's executor (the models, the heap's freeze: 110-157 ms
measured on 2026-12-24) while the load cell's reader keeps its newest bridge_stall + 16
samples (116 at 1 kHz); the older ones are dropped. The first sample taken after it is
then tens of milliseconds after the last one before: that jump of the stamps is the
bridge's own, and it degraded 2 of 6 clean realtime rig runs as "the rig sent no sample
for 18-23 ms ... in the taring". The watch of the samples starts afresh after configure;
a jump of the rig's stamps after that is still its silence.
"""

import time

import rclpy
from rclpy.lifecycle import TransitionCallbackReturn

from panto_ros.nodes.rig_bridge import RigBridge

MS = 1_000_000  # ns


def test_configure_longer_than_the_readers_depth_is_no_silence_of_the_rig(domain):
    rclpy.init(domain_id=domain, args=['--ros-args', '-p', 'mode:=realtime',
                                       '-p', 'predictor:=taylor'])
    try:
        node = RigBridge()
        try:
            node._watch_bursts(1000 * MS, time.monotonic())   # taken before configure
            assert node.on_configure(None) == TransitionCallbackReturn.SUCCESS
            assert node.core.phase == 'taring'
            # The oldest sample the reader kept, 41 ms of stamps after the one before.
            node._watch_bursts(1041 * MS, time.monotonic())
            assert node.silences == [] and node.degraded_reasons == []
            # From here on the rig's stamps are watched: 20 ms without one is its silence.
            node._watch_bursts(1042 * MS, time.monotonic())
            node._watch_bursts(1062 * MS, time.monotonic())
            assert [(s['phase'], round(s['length_ms'])) for s in node.silences] == [
                ('taring', 20)]
            assert any('the rig sent no sample for 20.0 ms' in r
                       for r in node.degraded_reasons), node.degraded_reasons
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown()
