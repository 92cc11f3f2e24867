"""How a run goes and ends: ``run`` (and ``start``), its verdict and its exit code.

``run(plan)`` claims the domain, starts the nodes, waits for the finisher's exit (or a
death, an interrupt, the timeout), stops the rest in order and returns a RunOutcome.
``conclude`` (which the launch file uses too) turns how the run ended into the exit
code (panto_ros.run.exits) and adds every reader's losses and a rig's trip to the
quality report (``_judge``). ``HardwareWatch`` names the hardware topics a
``--hardware external`` run still waits for. ``start`` runs the same in a background
thread (RunHandle). See docs/run_engine.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Callable, Mapping

from panto_ros import config as model_config
from panto_ros.run.domain import claim_domain, domain_id
from panto_ros.run.exits import (
    EXIT_DEGRADED,
    EXIT_FAILED,
    EXIT_NOT_PARKED,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_TRIPPED,
    EXIT_WRITE_FAILED,
    RIG_EXITS,
    Outcome,
    describe_exit,
)
from panto_ros.run.plan import LINE_REPORT, RIG_FINISHER, RunPlan, discovery_env
from panto_ros.run.processes import Launcher, NodeProcess


@dataclass
class RunOutcome:
    """What a run did: how it ended, its exit code, the reports it left.

    ``exit_code`` is what ``panto run`` exits with: 0 (FINISHED and every node stopped
    cleanly, the bag written when recording), 1 (DIED, TIMEOUT, a node that failed on
    stop or a missing bag), 3 or 7 (TRIPPED: parked, or not parked), 4 (degraded), 5 (the
    recorder could not write), 130 (INTERRUPTED by SIGINT or the stop event) or 143
    (INTERRUPTED by SIGTERM).
    """

    outcome: Outcome
    exit_code: int
    #: The node that ended the wait (FINISHED: pantograph_sim; DIED: the dead one).
    node: str | None = None
    #: The signal that interrupted the run (INTERRUPTED), if one did.
    signal: int | None = None
    #: Exit status of every node (negative: killed by that signal).
    codes: dict[str, int | None] = field(default_factory=dict)
    #: What went wrong, one sentence each (also given to ``log``).
    messages: list[str] = field(default_factory=list)
    #: quality_monitor's quality_report.json and pantograph_sim's loop report, if written.
    report: dict | None = None
    loop_report: dict | None = None
    #: The bag folder, when the recorder closed one (metadata.yaml is there).
    bag: Path | None = None
    #: rig_bridge's report (runs with a rig): phase, trips with their cause, tare.
    rig_report: dict | None = None
    #: The last output lines of every node.
    tails: dict[str, list[str]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Whether the run finished and nothing failed (exit code 0)."""
        return self.exit_code == EXIT_OK


@dataclass
class Ending:
    """How a run ends (``conclude``): panto run's exit code and the reports it read."""

    code: int
    report: dict | None = None
    loop_report: dict | None = None
    rig_report: dict | None = None
    bag: Path | None = None


def read_json(path: Path):
    """Return a report's JSON, or None when it is missing or unreadable."""
    try:
        with open(path, encoding='utf-8') as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run(plan: RunPlan, *, timeout: float | None = None,
        echo: Callable[[str], None] | None = print,
        log: Callable[[str], None] | None = _stderr,
        stop: threading.Event | None = None, handle_signals: bool = True,
        on_start: Callable[[Launcher], None] | None = None, stop_timeout: float = 15.0,
        env: dict | None = None, allow_degraded: bool = False) -> RunOutcome:
    """Start the plan's nodes, wait for the end of the run, stop them in order.

    First the domain is claimed (``claim_domain``): DomainBusy is raised, and nothing
    started, when another panto_ros run holds it. ``plan``: from ``plan_run``
    (configuration errors were raised there). ``timeout``: wall-clock limit (s), default
    ``plan.default_timeout()``. ``echo`` receives every node output line as ``[node]
    line`` (None: not echoed), ``log`` the launcher's own messages (a node died, ...).
    Setting ``stop`` stops the run as SIGINT would (INTERRUPTED, 130).
    ``handle_signals``: catch SIGINT and SIGTERM for the run (main thread only) and stop
    the nodes in order, instead of dying with the launcher. ``on_start`` is called with
    the Launcher once every process has started (tests disturb a running loop so).
    ``stop_timeout``: seconds a node gets after SIGINT before SIGTERM, then SIGKILL.
    ``env``: the nodes' base environment (default: this process's). ``allow_degraded``:
    a finished run whose verdict is degraded exits 0, not ``EXIT_DEGRADED``. Returns
    how the run ended, the exit code, the reports and the bag.
    """
    timeout = plan.default_timeout() if timeout is None else timeout
    lock = claim_domain(plan, env)
    launcher = Launcher(plan.nodes, env=env, echo=echo, stop_timeout=stop_timeout)
    signals = _Signals(stop if stop is not None else threading.Event(), handle_signals)
    said = _Said(log)
    watch = None
    try:
        launcher.start()
        if plan.hardware == 'external':
            watch = HardwareWatch(plan, said.tell, env)
        if on_start is not None:
            on_start(launcher)
        outcome, node, status = _wait_for_end(plan, launcher, timeout, signals.interrupted)
        codes = _stop_in_order(plan, launcher, outcome)
        missing = watch.close() if watch is not None else []
        end = conclude(plan, outcome, node, status, codes, said.say, sig=signals.first,
                       timeout=timeout, allow_degraded=allow_degraded, missing=missing)
        return RunOutcome(
            outcome=outcome, exit_code=end.code, node=node, signal=signals.first,
            codes=codes, messages=said.messages, report=end.report,
            loop_report=end.loop_report, bag=end.bag, rig_report=end.rig_report,
            tails={n: list(p.tail) for n, p in launcher.procs.items()})
    finally:
        if watch is not None:
            watch.close()
        lock.release()
        signals.restore()
        for p in launcher.procs.values():
            p.signal(signal.SIGKILL)


def _wait_for_end(plan: RunPlan, launcher: Launcher, timeout: float,
                  interrupted: threading.Event) -> tuple[Outcome, str | None, int | None]:
    """Wait for the finishers' end, a death, an interrupt or the timeout; a trip is one."""
    names = {s.name for s in plan.nodes}
    finishers = [f for f in plan.finishers if f in names] or None
    outcome, node, status = launcher.wait(finishers, timeout=timeout, interrupted=interrupted)
    if outcome is Outcome.DIED and node == RIG_FINISHER and status in RIG_EXITS:
        outcome = Outcome.TRIPPED
    return outcome, node, status


def _stop_in_order(plan: RunPlan, launcher: Launcher, outcome: Outcome
                   ) -> dict[str, int | None]:
    """Stop the nodes in the plan's order (a finisher that ended the run has exited)."""
    launcher.release_held()
    if outcome in (Outcome.FINISHED, Outcome.TRIPPED):
        return launcher.stop(order=plan.stop_order[1:])
    return launcher.stop(order=plan.stop_order)


class _Signals:
    """SIGINT and SIGTERM caught for a run (main thread only): they set ``interrupted``."""

    def __init__(self, interrupted: threading.Event, enabled: bool):
        self.interrupted = interrupted
        self.received: list[int] = []
        self._previous = {}
        if enabled and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        self.received.append(signum)
        # Not interrupted.set() here: the handler runs in the main thread between two
        # bytecodes, possibly inside interrupted.wait() holding the Event's lock, and
        # set() takes that (non-reentrant) lock: the run deadlocked
        # (test_run_outcome_interrupted hung once). A thread sets it once the lock is free.
        threading.Thread(target=self.interrupted.set, daemon=True).start()

    @property
    def first(self) -> int | None:
        """The first signal received, if any."""
        return self.received[0] if self.received else None

    def restore(self) -> None:
        """Put the handlers from before the run back."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class _Said:
    """The launcher's own messages: ``say`` keeps them (RunOutcome.messages), both log."""

    def __init__(self, log: Callable[[str], None] | None):
        self.messages: list[str] = []
        self._log = log

    def say(self, text: str) -> None:
        """Keep and log one sentence about what went wrong."""
        self.messages.append(text)
        self.tell(text)

    def tell(self, text: str) -> None:
        """Log one sentence (not kept: a progress message)."""
        if self._log is not None:
            self._log(f'panto run: {text}')


def conclude(plan: RunPlan, outcome: Outcome, node: str | None, status: int | None,
             codes: Mapping[str, int | None], say: Callable[[str], None], *,
             sig: int | None = None, timeout: float | None = None,
             allow_degraded: bool = False, missing: list[str] | None = None) -> Ending:
    """Return the exit code of a run whose nodes have all exited, and its reports.

    ``outcome``, ``node`` and ``status`` say how the run ended (a TRIPPED one's status is
    rig_bridge's exit code), ``codes`` every node's exit status. ``say`` gets one
    sentence for each thing that went wrong. ``panto run`` and the launch file both end
    here, so their exit codes agree. ``missing``: hardware topics that never had a
    publisher (``--hardware external``), named when the run timed out.
    """
    rig_report = read_json(plan.rig_report_path) if plan.rig_report_path else None
    if outcome is Outcome.TRIPPED:
        code = _trip_code(status, rig_report, say)
    else:
        code = _end_code(plan, outcome, node, status, say, sig, timeout, missing)
    stopped = _stop_code(plan, node, codes, say)  # said even when the run failed
    code = code or stopped
    bag = plan.bag if plan.record and (plan.bag / 'metadata.yaml').is_file() else None
    if plan.record and bag is None:
        say(f'the recorder left no bag at {plan.bag}')
        code = code or EXIT_FAILED
    if plan.pantographs > 1:
        combine_reports(plan)
    loop = read_json(plan.loop_report_path)
    report, degraded = _judge(plan, read_json(plan.report_path), loop, say, rig_report)
    if degraded and code == EXIT_OK:
        if allow_degraded:
            say('the verdict is degraded (allowed by --allow-degraded)')
        else:
            say(f'the verdict is degraded, exit {EXIT_DEGRADED} (--allow-degraded to '
                'accept it): ' + '; '.join(report.get('reasons') or []))
            code = EXIT_DEGRADED
    return Ending(code, report, loop, rig_report, bag)


def _trip_code(status: int | None, rig_report: dict | None,
               say: Callable[[str], None]) -> int:
    """Return the exit code of a TRIPPED run (3 parked, 7 not); say what tripped."""
    trip = ((rig_report or {}).get('trips') or [{}])[0]
    what = f'{trip.get("code", "?")}: {trip.get("reason", "see the rig report")}'
    if RIG_EXITS.get(status) == EXIT_NOT_PARKED and not (rig_report or {}).get('trips'):
        say('the run ended but the rig did NOT confirm its park: actuator position '
            "unknown (see rig_bridge's log)")
    elif RIG_EXITS.get(status) == EXIT_NOT_PARKED:
        say(f'the rig tripped and NOT parked: actuator position unknown ({what})')
    else:
        say(f'the rig tripped ({what}); the rig parked')
    return RIG_EXITS.get(status, EXIT_TRIPPED)


def _end_code(plan: RunPlan, outcome: Outcome, node: str | None, status: int | None,
              say: Callable[[str], None], sig: int | None, timeout: float | None,
              missing: list[str] | None) -> int:
    """Return the exit code of how the run ended (but a trip); say what went wrong."""
    if outcome is Outcome.DIED and node == 'recorder' and status == EXIT_WRITE_FAILED:
        say(f'the recorder could not write the bag {plan.bag} (see its error); stopped '
            'the others')
        return EXIT_WRITE_FAILED
    if outcome is Outcome.DIED:
        say(f'node {node!r} died ({describe_exit(status)}); stopped the others')
        return EXIT_FAILED
    if outcome is Outcome.TIMEOUT:
        say(f'the run did not finish within {timeout:g} s wall time; stopped the nodes'
            + (f'; the rig hardware never published {", ".join(missing)}' if missing
               else ''))
        return EXIT_FAILED
    if outcome is Outcome.INTERRUPTED:
        name = signal.Signals(sig).name if sig else 'stop requested'
        say(f'interrupted ({name}); nodes stopped')
        return 128 + sig if sig else EXIT_SIGINT
    return EXIT_OK


def _stop_code(plan: RunPlan, node: str | None, codes: Mapping[str, int | None],
               say: Callable[[str], None]) -> int:
    """Return the first failure of the nodes stopped in order (0: none); say each."""
    code = EXIT_OK
    for n, c in codes.items():
        if n == 'recorder' and c == EXIT_WRITE_FAILED and n != node:
            say(f'the recorder could not write all of the bag {plan.bag} (see its error)')
            code = code or EXIT_WRITE_FAILED
        elif c not in (0, None) and n != node:
            say(f'node {n!r} failed on stop ({describe_exit(c)})')
            code = code or EXIT_FAILED
    return code


def _judge(plan: RunPlan, report: dict | None, loop: dict | None, say,
           rig_report: dict | None = None) -> tuple[dict | None, bool]:
    """Add every reader's losses, the recorder's and a rig's trip to the quality report.

    Returns the report and whether it is degraded. A trip in ``rig_report`` makes the
    verdict 'tripped' (panto_ros.analysis.verdict.apply_rig, as ``panto analyze`` reads
    the bag's rig/status), so no report of a tripped run says passed.
    """
    if report is None:
        return None, False
    from panto_ros.analysis import verdict
    nodes, bag, extra = _run_losses(plan, loop)
    report['losses'], report['bag'] = nodes, bag
    # What rig_bridge rode (its stalls, hardware bursts, skipped steps, load-cell drift):
    # the run's figures are doubtful, so the verdict says degraded with the reason.
    extra = list(extra) + [f'rig_bridge: {r}' for r in
                           (rig_report or {}).get('degraded_reasons') or []]
    rig = verdict.rig_outcome(report=rig_report) if rig_report else None
    if extra:
        reasons = list(report.get('reasons') or []) + extra
        if plan.pantographs > 1:
            # The run's verdict combines the pantographs'; lost samples make it doubtful.
            report.update(reasons=reasons, verdict=verdict.DEGRADED, passed=False,
                          degraded=True)
        else:
            judged = (report.get('analysis') or report.get('evaluation') or {})
            report.update(verdict.judge(judged.get('checks'), judged.get('samples', 0),
                                        reasons))
    if rig and (rig['tripped'] or rig['park'] == verdict.NOT_PARKED):
        verdict.apply_rig(report, rig)
    try:
        from panto_ros.nodes.common import write_json
        write_json(str(plan.report_path), report)
    except OSError as exc:
        say(f"could not add the readers' losses or the rig's trip to {plan.report_path}: "
            f'{exc}')
    return report, bool(report.get('degraded'))


def combine_reports(plan: RunPlan) -> None:
    """Write the run's reports of several pantographs: pantograph 1's, with a list of all.

    quality_report.json and loop_report.json hold pantograph 1's (the leading one's)
    figures at the top, as a one-pantograph run does, and ``pantographs``: one report
    per pantograph (``index`` from 1, ``offset_m`` along the track from pantograph 1).
    """
    from panto_ros.nodes.common import write_json
    for target, stem in ((plan.report_path, 'quality_report'),
                         (plan.loop_report_path, 'loop_report')):
        parts = [read_json(plan.bag / f'{stem}_{i}.json')
                 for i in range(1, plan.pantographs + 1)]
        if parts[0] is None:
            continue
        out = dict(parts[0])
        out['spacing_m'] = plan.spacing
        out['pantographs'] = [
            dict(p or {}, index=i, offset_m=-(i - 1) * plan.spacing)
            for i, p in enumerate(parts, start=1)]
        if stem == 'quality_report':
            # The figures at the top are pantograph 1's; the verdict is the run's.
            from panto_ros.analysis import verdict
            run_verdict = verdict.combine(parts)
            notes = list(out.get('notes') or []) + run_verdict.pop('run_notes')
            out.update(run_verdict, notes=notes)
        write_json(str(target), out)


def _run_losses(plan: RunPlan, loop: dict | None) -> tuple[dict, dict | None, list[str]]:
    """Return every node's reader counts per stream, the bag's completeness and reasons.

    The counts are the readers' own (``nodes.common.ReaderLoss``): the monitors' in
    their reports, pantograph_sim's in the loop report (its wire misses counted against
    what the catenary sent), the catenary's in line_report.json, the recorder's in
    metadata.yaml (``reader_losses``); the bag's completeness: ``_bag_losses``. With
    several pantographs each has its topics (``/pantograph_i/contact_force``) and its
    loop figures (the loop report's ``pantographs`` list).
    """
    from panto_ros.analysis import losses
    line = read_json(plan.bag / LINE_REPORT)
    nodes: dict[str, dict] = {}
    if plan.pantographs > 1:
        loops = [(f'/pantograph_{i}', lp or {}) for i, lp in
                 enumerate((loop or {}).get('pantographs') or [], start=1)]
    else:
        loops = [('', loop or {})]
    for i, (ns, lp) in enumerate(loops, start=1):
        suffix = f'_{i}' if ns else ''
        monitor = read_json(plan.bag / f'quality_report{suffix}.json') or {}
        if monitor.get('readers'):
            nodes[f'{ns.lstrip("/")}/quality_monitor'.lstrip('/')] = monitor['readers']
        line_values = None
        if line and not ns:
            line_values = {'samples': line.get('samples'), 'resent': line.get('resent')}
        wire = losses.wire_entry(lp.get('readers'), line_values)
        if wire:
            nodes[f'{ns.lstrip("/")}/pantograph_sim'.lstrip('/')] = {'wire/excitation': wire}
    if line and line.get('readers'):
        nodes['catenary'] = line['readers']
    if not plan.record:
        return nodes, None, []
    bag = _bag_losses(plan, loops, nodes)
    return nodes, bag, losses.recorder_reasons(bag)


def _bag_losses(plan: RunPlan, loops: list[tuple[str, dict]], nodes: dict[str, dict]
                ) -> dict:
    """Return the bag's completeness; add the recorder's reader counts to ``nodes``.

    The bag is complete when the recorder holds every sample that was sent: every step
    is one contact_force and one panhead/state sample, plus t0 and each re-send
    (``retransmits``); the recorder's sequence numbers count the other streams' gaps.
    """
    from panto_ros.analysis import losses
    meta = model_config.read_yaml(plan.bag / 'metadata.yaml') if \
        (plan.bag / 'metadata.yaml').is_file() else None
    info = (meta or {}).get('rosbag2_bagfile_information') or {}
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info.get('topics_with_message_count') or []}
    try:
        readers = json.loads(((info.get('custom_data') or {}).get('reader_losses')) or '{}')
    except ValueError:
        readers = {}
    if readers:
        nodes['recorder'] = readers
    sent = {}
    for ns, lp in loops:
        if not lp.get('final'):
            continue
        for topic, n in ((f'{ns}/contact_force', int(lp.get('steps') or 0) + 1
                          + int(lp.get('retransmits') or 0)),
                         (f'{ns}/panhead/state', int(lp.get('steps') or 0) + 1)):
            if topic in counts:  # else not recorded (a recorder told to leave it out)
                sent[topic] = n
    return losses.bag_status({t: e for t, e in readers.items() if any(
        t.endswith(s) for s in losses.LOOP_TOPICS)}, counts, sent)


class HardwareWatch:
    """Say which rig hardware topics have no publisher yet (``--hardware external``).

    rig_bridge waits for the hardware before it tares; this says what it waits for, so a
    run whose rig drivers are not up names the missing topics instead of waiting in
    silence: after ``first_s``, then every ``every_s``, until each topic of
    ``plan.hardware_topics`` has a publisher (then once: found). A graph query from a node
    of its own in this process (no publisher but rclpy's own, a name no panto_ros node
    has), on the nodes' domain and discovery range.
    """

    def __init__(self, plan: RunPlan, say: Callable[[str], None],
                 environ: Mapping[str, str] | None = None, *, first_s: float = 2.0,
                 every_s: float = 10.0, poll_s: float = 0.2):
        self.topics = list(plan.hardware_topics)
        self.missing = list(self.topics)
        self._say = say
        self._env = dict(os.environ if environ is None else environ)
        self._network = plan.network
        self._times = (first_s, every_s, poll_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name='hardware-watch',
                                        daemon=True)
        self._thread.start()

    def _init(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        # rcl reads the discovery range from the environment at init: the nodes' own.
        disc = discovery_env(self._network, self._env)[0]
        saved = {k: os.environ.get(k) for k in disc}
        os.environ.update(disc)
        try:
            ctx = Context()
            rclpy.init(context=ctx, domain_id=domain_id(self._env),
                       signal_handler_options=SignalHandlerOptions.NO)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        node = Node('panto_run_hardware_watch', context=ctx, start_parameter_services=False,
                    enable_rosout=False)
        return rclpy, ctx, node

    def _watch(self) -> None:
        first_s, every_s, poll_s = self._times
        try:
            rclpy, ctx, node = self._init()
        except Exception as exc:  # noqa: BLE001 - the run goes on; the bridge still waits
            self._say(f'cannot watch the rig hardware topics ({exc}); rig_bridge waits for '
                      f'{", ".join(self.topics)}')
            return
        try:
            start = time.monotonic()
            due = start + first_s
            while not self._stop.is_set():
                self.missing = [t for t in self.topics if node.count_publishers(t) == 0]
                now = time.monotonic()
                if not self.missing:
                    self._say('rig hardware found: ' + ', '.join(
                        f'{t} ({node.count_publishers(t)} publisher(s))' for t in self.topics))
                    return
                if now >= due:
                    domain = domain_id(self._env)
                    self._say(f'--hardware external: waiting for the rig hardware: no '
                              f'publisher on {", ".join(self.missing)} after '
                              f'{now - start:.0f} s (ROS_DOMAIN_ID={domain}, '
                              f'{"network" if self._network else "this host only"}); '
                              'rig_bridge tares once they publish; Ctrl-C stops the run')
                    due = now + every_s
                self._stop.wait(poll_s)
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)

    def close(self) -> list[str]:
        """Stop watching; return the topics that never had a publisher."""
        self._stop.set()
        self._thread.join(10.0)
        return list(self.missing)


class RunHandle:
    """A run in a background thread (``start``): the processes while it runs, its outcome.

    For callers that act on a running loop (tests that publish commands or freeze a
    node): ``launcher`` gives the processes, ``stop()`` ends the run as SIGINT would
    (nodes stopped in order) and ``wait()`` returns the RunOutcome.
    """

    def __init__(self, plan: RunPlan, **kwargs):
        self.plan = plan
        self.launcher: Launcher | None = None
        self._stop = threading.Event()
        self._started = threading.Event()
        self._outcome: RunOutcome | None = None
        self._error: BaseException | None = None
        user_on_start = kwargs.pop('on_start', None)

        def on_start(lnch: Launcher) -> None:
            self.launcher = lnch
            self._started.set()
            if user_on_start is not None:
                user_on_start(lnch)

        def target() -> None:
            try:
                self._outcome = run(plan, stop=self._stop, handle_signals=False,
                                    on_start=on_start, **kwargs)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller's wait()
                self._error = exc
            finally:
                self._started.set()

        self._thread = threading.Thread(target=target, name='panto-run', daemon=True)
        self._thread.start()
        self._started.wait()
        if self._error is not None:
            raise self._error

    @property
    def procs(self) -> dict[str, NodeProcess]:
        """The node processes by name."""
        return self.launcher.procs if self.launcher is not None else {}

    def done(self) -> bool:
        """Whether the run has ended (its outcome is ready)."""
        return not self._thread.is_alive()

    def wait(self, timeout: float | None = None) -> RunOutcome:
        """Wait for the end of the run and return its outcome."""
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError(f'the run did not end within {timeout} s')
        if self._error is not None:
            raise self._error
        return self._outcome

    def stop(self, timeout: float | None = None) -> RunOutcome:
        """Stop the run (nodes in order, as on SIGINT) and return its outcome."""
        self._stop.set()
        return self.wait(timeout)


def start(plan: RunPlan, **kwargs) -> RunHandle:
    """Start ``run(plan, **kwargs)`` in the background; returns once every node started.

    Signals stay with the caller (``handle_signals`` is off); ``stop`` is the handle's.
    """
    return RunHandle(plan, **kwargs)
