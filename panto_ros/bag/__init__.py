"""rosbag2-compatible MCAP bag I/O without rclpy: :class:`BagWriter` and :class:`BagReader`.

A bag is a rosbag2 folder (``metadata.yaml`` + ``<folder>_0.mcap``, jazzy layout) that
``ros2 bag``, rosbags, Foxglove and the ``mcap`` tools open. The reader also takes bare
``.mcap`` files from other writers, recovers bags whose writer was killed, and checks
every CRC the file carries (damaged chunks are skipped and listed as :class:`Damage`).
Modules: :mod:`.framing` (MCAP record layouts), :mod:`.reader`, :mod:`.decode`
(vectorised CDR decoding), :mod:`.cdr` (vectorised CDR serialisation, for writing large
bags in tests and benchmarks), :mod:`.mcapwriter` and :mod:`.writer`.
"""

from panto_ros.bag.decode import read_joint_state, read_odometry, read_topic, read_wrench
from panto_ros.bag.errors import (
    BagCorruptionWarning,
    BagError,
    BagRecoveryWarning,
    BagWriteError,
    Damage,
)
from panto_ros.bag.reader import BagReader
from panto_ros.bag.writer import BagWriter

__all__ = ['BagCorruptionWarning', 'BagError', 'BagReader', 'BagRecoveryWarning', 'BagWriteError',
           'BagWriter', 'Damage', 'read_joint_state', 'read_odometry', 'read_topic',
           'read_wrench']
