"""How a run ends: its ``Outcome`` and ``panto run``'s exit codes.

``panto run`` and the launch file end with the same codes (``outcome.conclude``); a
supervisor tells its own SIGTERM (143) from a user's Ctrl-C (130) by them.
"""

from __future__ import annotations

import enum
import signal

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_CONFIG = 2
#: The rig's safety envelope tripped (or its e-stop was pressed); the rig parked.
EXIT_TRIPPED = 3
#: The run finished but its verdict is degraded (quality_report.json ``reasons``), and
#: ``allow_degraded`` was not given.
EXIT_DEGRADED = 4
#: The recorder could not write the bag (unwritable folder, full disk, file-size limit).
EXIT_WRITE_FAILED = 5
#: The ROS domain already carries a panto_ros run (lock held, or nodes found); nothing ran.
EXIT_DOMAIN_BUSY = 6
#: The rig tripped and the measured actuator state did not confirm its park: the actuator
#: position is unknown (rig_bridge's own EXIT_NOT_PARKED).
EXIT_NOT_PARKED = 7
#: rig_bridge's exit codes that end a run as TRIPPED, and panto run's code for each.
RIG_EXITS = {EXIT_TRIPPED: EXIT_TRIPPED, EXIT_NOT_PARKED: EXIT_NOT_PARKED}
EXIT_SIGINT = 128 + signal.SIGINT    # 130
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143


class Outcome(str, enum.Enum):
    """How a run ended (a str, so it also compares equal to its value)."""

    #: pantograph_sim ran its duration and exited 0; the others were stopped in order.
    FINISHED = 'finished'
    #: A node exited on its own before the end (``RunOutcome.node`` names it).
    DIED = 'died'
    #: SIGINT, SIGTERM or the caller's stop event (``RunOutcome.signal``).
    INTERRUPTED = 'interrupted'
    #: The run did not end within its wall-clock limit.
    TIMEOUT = 'timeout'
    #: A run with a rig: the envelope tripped or the e-stop was pressed, and rig_bridge
    #: exited EXIT_TRIPPED (the rig parked; ``panto run`` exits 3) or EXIT_NOT_PARKED (the
    #: park was not confirmed; ``panto run`` exits 7).
    TRIPPED = 'tripped'


def describe_exit(code: int | None) -> str:
    """'exit code 2' or 'killed by SIGKILL'."""
    if code is None:
        return 'still running'
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exit code {code}' + (' (configuration error)' if code == 2 else '')
