"""One run per ROS domain: ``claim_domain`` takes the domain for a run, or refuses it.

An exclusive ``flock`` per ROS domain on this host (``DomainLock``), held for the run,
refuses a second run however close together they start; with ``network`` a DDS probe
(``probe_domain``) also looks for panto_ros nodes of other hosts. Refused:
``DomainBusy`` (exit 6), and nothing started.
"""

from __future__ import annotations

import os
from pathlib import Path
import time
from typing import TYPE_CHECKING, Mapping

from panto_ros.physics.params import ConfigError
from panto_ros.run.exits import EXIT_DOMAIN_BUSY

if TYPE_CHECKING:
    from panto_ros.run.plan import RunPlan


class DomainBusy(Exception):
    """The ROS domain already carries a panto_ros run; nothing was started."""

    exit_code = EXIT_DOMAIN_BUSY


def domain_id(environ: Mapping[str, str] | None = None) -> int:
    """Return the ROS_DOMAIN_ID the nodes will use (0 when unset)."""
    text = (os.environ if environ is None else environ).get('ROS_DOMAIN_ID') or '0'
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f'ROS_DOMAIN_ID={text!r} is not an integer') from None


def _busy_message(domain: int, what: str) -> str:
    return (f'ROS domain {domain} already carries a panto_ros run ({what}); two runs on '
            f'one domain mix their samples. Choose another domain, e.g. '
            f'ROS_DOMAIN_ID={(domain + 1) % 233} panto run ..., or stop the other run')


class DomainLock:
    """An exclusive lock per ROS domain on this host, held for the whole run.

    ``fcntl.flock`` on ``<tmp>/panto_ros-domain-<id>.lock``: two ``panto run`` on one
    domain on this host cannot both hold it, however close together they start (a DDS
    probe alone races: discovery takes about 0.6 s). The kernel drops the lock when
    the process ends, so a killed run leaves no stale lock. The file holds the pid and
    run id of the holder, for the message.
    """

    def __init__(self, domain: int, run_id: str = ''):
        import fcntl
        import tempfile
        self.domain = domain
        self.path = Path(tempfile.gettempdir()) / f'panto_ros-domain-{domain}.lock'
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        except PermissionError:  # another user's lock file: flock works read-only too
            fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = ''
            try:
                holder = os.pread(fd, 200, 0).decode(errors='replace').strip()
            except OSError:
                pass
            os.close(fd)
            raise DomainBusy(_busy_message(domain, f'lock {self.path} held'
                                           + (f' by {holder}' if holder else ''))) from None
        self.fd = fd
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f'pid {os.getpid()} run {run_id}\n'.encode(), 0)
        except OSError:
            pass

    def release(self) -> None:
        """Drop the lock (idempotent)."""
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor releases the flock
            self.fd = None


#: Seconds the --network probe listens for panto_ros nodes of other hosts.
PROBE_S = 2.0


def probe_domain(domain: int, seconds: float = PROBE_S) -> list[str]:
    """Return the panto_ros nodes (``/ns/name``) DDS discovery finds on ``domain``.

    For ``--network`` runs, whose peers may be on other hosts the lock cannot see.
    Listens for ``seconds`` (discovery takes about 0.6 s on a quiet network).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from panto_ros.nodes.common import PANTO_NODES
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = None
    try:
        node = Node('panto_run_probe', context=ctx, start_parameter_services=False,
                    enable_rosout=False)
        end = time.monotonic() + seconds
        found: list[str] = []
        while time.monotonic() < end and not found:
            found = [f'{ns.rstrip("/")}/{name}' for name, ns in
                     node.get_node_names_and_namespaces() if name in PANTO_NODES]
            time.sleep(0.1)
        return found
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def claim_domain(plan: RunPlan, environ: Mapping[str, str] | None = None) -> DomainLock:
    """Take the domain for ``plan``'s run, or raise DomainBusy naming it.

    The per-domain lock always; with ``plan.network`` also a DDS probe for panto_ros
    nodes of other hosts (the lock's holder has released it if the probe fails).
    """
    domain = domain_id(environ)
    lock = DomainLock(domain, plan.run_id)
    if plan.network:
        found = probe_domain(domain)
        if found:
            lock.release()
            raise DomainBusy(_busy_message(domain, 'nodes found: ' + ', '.join(found)))
    return lock


