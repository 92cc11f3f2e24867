"""The OS processes of a run: ``NodeProcess`` (one node) and ``Launcher`` (all of them).

Each node is ``sys.executable -m panto_ros.nodes.<node>`` with the parent's whole
environment (``child_env``), in its own session, so that a Ctrl-C in the terminal reaches
the launcher alone and the nodes are stopped in order, and with PR_SET_PDEATHSIG, so a
killed launcher leaves no orphans. A node that does not stop within ``stop_timeout``
after SIGINT gets SIGTERM, then SIGKILL.
"""

from __future__ import annotations

import collections
import os
from pathlib import Path
import signal
import subprocess
import threading
import time
from typing import Callable

from panto_ros.nodes import params as node_params
from panto_ros.run.exits import Outcome
from panto_ros.run.plan import STOP_ORDER, NodeSpec


def child_env(base: dict | None = None) -> dict:
    """Return the parent's whole environment plus what the nodes need.

    The whole environment: the ROS wheels' LD_LIBRARY_PATH bootstrap must survive
    (PLATFORM.md). OPENBLAS_NUM_THREADS=1 unless set: small per-step solves are several
    times faster single-threaded on 2 cores.
    """
    env = dict(os.environ if base is None else base)
    env.setdefault('OPENBLAS_NUM_THREADS', '1')
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    # A source checkout is importable in the children as it is here.
    root = str(Path(__file__).resolve().parents[2])
    paths = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
    if root not in paths:
        env['PYTHONPATH'] = os.pathsep.join([root, *paths])
    return env


def _die_with_parent() -> None:
    """Child side of Popen: ask the kernel for SIGTERM when the launcher dies."""
    try:
        import ctypes
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    # Ignored until the recorder installs its handler (an ignored signal stays ignored
    # across exec): an early release request must not kill a recorder still starting.
    signal.signal(getattr(signal, node_params.RELEASE_HELD_SIGNAL), signal.SIG_IGN)


#: The recorder's output lines the launcher waits for (``Launcher.release_held``).
RECORDER_MARKS = (node_params.HELD_RELEASED, node_params.HELD_RECORDED)


class NodeProcess:
    """A running node: its process, its last output lines."""

    def __init__(self, spec: NodeSpec, env: dict, echo: Callable[[str], None] | None,
                 log_lines: int = 40, marks: tuple[str, ...] = ()):
        self.spec = spec
        self.name = spec.name
        self.tail = collections.deque(maxlen=log_lines)
        self._echo = echo
        #: Output lines seen containing each of ``marks`` (set once seen).
        self.marks = {m: threading.Event() for m in marks}
        self.proc = subprocess.Popen(
            spec.argv(), env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1, start_new_session=True,
            preexec_fn=_die_with_parent)
        self.stop_requested = False
        self._reader = threading.Thread(target=self._read, name=f'log-{self.name}',
                                        daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = line.rstrip('\n')
            self.tail.append(line)
            for mark, seen in self.marks.items():
                if mark in line:
                    seen.set()
            if self._echo is not None:
                self._echo(f'[{self.name}] {line}')
        self.proc.stdout.close()

    @property
    def returncode(self) -> int | None:
        """Exit status, None while running."""
        return self.proc.poll()

    def signal(self, sig: int) -> None:
        """Send ``sig`` if the process still runs."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def wait_output(self, timeout: float = 2.0) -> None:
        """Wait until the output reader has seen the end of the output."""
        self._reader.join(timeout)


class Launcher:
    """Start node processes, watch them, stop them in order."""

    def __init__(self, specs: list[NodeSpec], *, env: dict | None = None,
                 echo: Callable[[str], None] | None = print, stop_timeout: float = 15.0):
        self.specs = specs
        self.env = child_env(env)
        self.echo = echo
        self.stop_timeout = stop_timeout
        self.procs: dict[str, NodeProcess] = {}
        self._lock = threading.Lock()

    def start(self) -> None:
        """Start every node (listeners first)."""
        echo = self._echo_line if self.echo is not None else None
        for spec in self.specs:
            marks = RECORDER_MARKS if spec.name == 'recorder' else ()
            self.procs[spec.name] = NodeProcess(spec, {**self.env, **spec.env}, echo,
                                                marks=marks)

    def release_held(self, timeout: float = 3.0) -> bool:
        """Have a recorder still holding latched topics record them now; wait for it.

        Called before the nodes are stopped: they go before the recorder, and a
        latched topic's sample goes with its publisher. A recorder that released them
        (the loop started) is left alone. True once the recorder says they are in.
        """
        rec = self.procs.get('recorder')
        if rec is None or rec.returncode is not None or \
                rec.marks[node_params.HELD_RELEASED].is_set():
            return False
        done = rec.marks[node_params.HELD_RECORDED]
        done.clear()
        rec.signal(getattr(signal, node_params.RELEASE_HELD_SIGNAL))
        return done.wait(timeout)

    def _echo_line(self, line: str) -> None:
        with self._lock:
            self.echo(line)

    def exited(self) -> dict[str, int]:
        """Nodes that have exited, with their status."""
        return {n: p.returncode for n, p in self.procs.items() if p.returncode is not None}

    def wait(self, finisher, *, timeout: float, interrupted: threading.Event,
             poll: float = 0.05) -> tuple[Outcome, str | None, int | None]:
        """Wait until the finisher(s) exit 0, a node dies, an interrupt, or the timeout.

        ``finisher`` is a node name or a collection of them (every one must exit 0; a
        finisher that exits 0 before the others is not a death). Returns (outcome,
        node, status): ``node`` and ``status`` are the node that exited and its exit
        status (FINISHED, DIED), else None.
        """
        finishers = {finisher} if isinstance(finisher, str) or finisher is None \
            else set(finisher)
        end = time.monotonic() + timeout
        while True:
            # The interrupt first: a SIGTERM to the whole process group (systemd, a
            # container stop) also ends nodes, and that is the interrupt, not a death.
            if interrupted.is_set():
                return Outcome.INTERRUPTED, None, None
            exited = self.exited()
            for name, code in exited.items():
                if name in finishers and code == 0:
                    continue
                return Outcome.DIED, name, code
            done = [n for n in finishers if n is not None and exited.get(n) == 0]
            if done and len(done) == len(finishers):
                return Outcome.FINISHED, sorted(done)[0], 0
            if time.monotonic() > end:
                return Outcome.TIMEOUT, None, None
            interrupted.wait(poll)

    def stop(self, order=STOP_ORDER) -> dict[str, int | None]:
        """Stop the nodes in ``order`` (a tuple entry is stopped together)."""
        for group in order:
            names = (group,) if isinstance(group, str) else group
            procs = [self.procs[n] for n in names if n in self.procs]
            for p in procs:
                p.stop_requested = True
                p.signal(signal.SIGINT)
            self._reap(procs)
        leftover = [p for p in self.procs.values() if p.returncode is None]
        for p in leftover:
            p.signal(signal.SIGINT)
        self._reap(leftover)
        for p in self.procs.values():
            p.wait_output()
        return {n: p.returncode for n, p in self.procs.items()}

    def _reap(self, procs: list[NodeProcess]) -> None:
        for sig, wait in ((None, self.stop_timeout), (signal.SIGTERM, 5.0),
                          (signal.SIGKILL, 5.0)):
            if sig is not None:
                for p in procs:
                    if p.returncode is None:
                        if self.echo:
                            self._echo_line(f'panto run: {p.name} did not stop; sending '
                                            f'{signal.Signals(sig).name}')
                        p.signal(sig)
            end = time.monotonic() + wait
            for p in procs:
                try:
                    p.proc.wait(max(0.0, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
            if all(p.returncode is not None for p in procs):
                return


