"""The launch file's exit code on Ctrl-C does not depend on the order of the exits.

On Ctrl-C every node takes the terminal's SIGINT as launch does, and launch may handle a
node's exit before its own Shutdown: a monitor's exit 0 then looked like a death (exit
1), pantograph_sim's like the end of the run (exit 0 or 4). Here the launch file's
``_LaunchRun`` gets each node's exit and the Ctrl-C's Shutdown in every order launch
could handle them (the real launch_ros actions, the plans of ``plan_run``), and the end
it computes must be the same in all of them. No process starts: under a second.
"""

import importlib.util
import itertools
import json
from pathlib import Path
import signal
import types

import pytest

from panto_ros.run.config import RunConfig
from panto_ros.run.exits import EXIT_SIGINT, Outcome
from panto_ros.run.outcome import conclude
from panto_ros.run.plan import plan_run

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'launch' / 'panto_ros.launch.py'


def _missing() -> str | None:
    for module in ('launch', 'launch_ros'):
        spec = importlib.util.find_spec(module)
        if spec is None or spec.origin is None:  # (this repository's launch/ folder)
            return f'{module} is not installed (not on PyPI: shared/ros2-tools, PLATFORM.md)'
    return None


pytestmark = pytest.mark.skipif(_missing() is not None, reason=_missing() or '')


@pytest.fixture(scope='module')
def launch_file():
    spec = importlib.util.spec_from_file_location('panto_ros_launch_file', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


CTRL_C = object()  # the Ctrl-C's place among the exits
STOP = object()  # launch's Shutdown of the launch file's own (a node died)


class Case:
    """A planned run (``plan_run``, its launch_ros nodes) whose exits are replayed."""

    def __init__(self, launch_file, tmp_path, *, sim=True, reports=None, **cfg):
        """Plan it; ``reports``: finisher -> its report's ``interrupted``."""
        self.launch_file, self.sim = launch_file, sim
        bag = tmp_path / 'bag'
        self.plan = plan_run(RunConfig(mode='lockstep', duration=1.0, bag=str(bag), **cfg),
                             tmp_path / 'params')
        bag.mkdir()
        (bag / 'metadata.yaml').write_text('')  # the recorder's bag, closed
        for name, interrupted in (reports or {}).items():
            Path(self.plan.node(name).parameters['report_path']).write_text(
                json.dumps({'interrupted': interrupted}))
        self.nodes = launch_file._launch_nodes(self.plan, sim)

    def end(self, order):
        """Feed the exits (name, code) and CTRL_C in ``order``; return the end, exit code.

        Launch's SIGINT handler sets the context's is_shutdown at once and queues the
        Shutdown: our OnShutdown handler sees it after the exits launch handles in
        between (here: the next one). The end is what ``_ending`` says but its signal
        (with the Ctrl-C handled after every exit, launch never saw it: the stop is no
        signal's then, exit 130 as well); the exit code is ``conclude``'s from it.
        """
        run = self.launch_file._LaunchRun(self.plan, self.nodes, False)
        got = []
        run._conclude = lambda: got.append(run._ending())
        context = types.SimpleNamespace(is_shutdown=False)
        pending = None
        for item in order:
            if item is CTRL_C or item is STOP:
                context.is_shutdown = True
                pending = types.SimpleNamespace(due_to_sigint=item is CTRL_C)
                continue
            run._exit(*item, context)
            if pending is not None:
                run._on_shutdown(pending, context)
                pending = None
        assert len(got) == 1, got
        outcome, node, code, sig = got[0]
        assert sig in (None, signal.SIGINT) and (sig is None or outcome is Outcome.INTERRUPTED)
        end = conclude(self.plan, outcome, node, code, run.exited, [].append, sig=sig)
        return outcome, node, code, end.code


def every_order(exits):
    """Each order of ``exits`` with the Ctrl-C anywhere among them."""
    for perm in itertools.permutations(exits):
        for k in range(len(perm) + 1):
            yield [*perm[:k], CTRL_C, *perm[k:]]


ONE = [('pantograph_sim', 0), ('catenary', 0), ('quality_monitor', 0), ('recorder', 0)]
RIG = [('virtual_rig', 0), ('catenary', 0), ('quality_monitor', 0)]
RIG_FILE = str(ROOT / 'config' / 'rigs' / 'virtual.yaml')
INTERRUPTED = (Outcome.INTERRUPTED, None, None, EXIT_SIGINT)


def test_ctrl_c_of_a_healthy_run_is_interrupted_whatever_the_order(launch_file, tmp_path):
    case = Case(launch_file, tmp_path, reports={'pantograph_sim': True})
    ends = [case.end(order) for order in every_order(ONE)]
    assert len(ends) == 120
    assert set(ends) == {INTERRUPTED}


def test_a_run_that_reached_its_end_is_finished_whatever_the_order(launch_file, tmp_path):
    # pantograph_sim ran its duration (its report says so): a Ctrl-C while the others
    # stop, or one whose Shutdown launch handled before that exit, changes nothing.
    case = Case(launch_file, tmp_path, reports={'pantograph_sim': False})
    ends = {case.end(order) for order in every_order(ONE)}
    assert ends == {(Outcome.FINISHED, 'pantograph_sim', 0, 0)}


@pytest.mark.parametrize('second', [True, False])
def test_two_pantographs_finish_only_if_both_reached_their_end(launch_file, tmp_path,
                                                               second):
    case = Case(launch_file, tmp_path, pantographs=2, spacing=100.0,
                reports={'pantograph_sim_1': False, 'pantograph_sim_2': second})
    exits = [('pantograph_sim_1', 0), ('pantograph_sim_2', 0), ('catenary', 0),
             ('quality_monitor_1', 0)]
    # (the other two last, in one order: 6 nodes would make 5040 orders)
    tail = [('quality_monitor_2', 0), ('recorder', 0)]
    ends = {case.end(order + tail) for order in every_order(exits)}
    assert ends == ({INTERRUPTED} if second else
                    {(Outcome.FINISHED, 'pantograph_sim_1', 0, 0)})


@pytest.mark.parametrize('code', [3, 7])
def test_a_trip_ends_the_run_whatever_the_order(launch_file, tmp_path, code):
    case = Case(launch_file, tmp_path, rig=RIG_FILE, reports={'rig_bridge': False})
    ends = {case.end(order + [('recorder', 0)])
            for order in every_order([('rig_bridge', code), *RIG])}
    assert ends == {(Outcome.TRIPPED, 'rig_bridge', code, code)}


def test_ctrl_c_during_a_trips_park_is_interrupted_never_finished(launch_file, tmp_path):
    # rig_bridge stopped by the SIGINT before its park ended exits 0 (its report:
    # interrupted): never the run's normal end, so never exit 0 after a trip.
    case = Case(launch_file, tmp_path, rig=RIG_FILE, reports={'rig_bridge': True})
    ends = {case.end(order + [('recorder', 0)])
            for order in every_order([('rig_bridge', 0), *RIG])}
    assert ends == {INTERRUPTED}


def test_without_the_simulated_pantograph_ctrl_c_is_the_end(launch_file, tmp_path):
    case = Case(launch_file, tmp_path, sim=False)
    exits = [('catenary', 0), ('quality_monitor', 0), ('recorder', 0)]
    ends = {case.end(order) for order in every_order(exits)}
    assert ends == {(Outcome.FINISHED, None, None, 0)}


def test_a_death_is_a_death_with_or_without_ctrl_c(launch_file, tmp_path):
    # The monitor exits on its own (1): launch stops the others (exit 0 on its SIGINT).
    case = Case(launch_file, tmp_path, reports={'pantograph_sim': True})
    order = [('quality_monitor', 1), STOP, ('pantograph_sim', 0), ('catenary', 0),
             ('recorder', 0)]
    assert case.end(order) == (Outcome.DIED, 'quality_monitor', 1, 1)
    # ... and a Ctrl-C on top of it (launch's first Shutdown was the launch file's).
    assert case.end([*order[:3], CTRL_C, *order[3:]]) == (
        Outcome.DIED, 'quality_monitor', 1, 1)
