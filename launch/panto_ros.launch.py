"""The HIL loop for users of a full ROS 2 install: ``ros2 launch panto_ros panto_ros.launch.py``.

The nodes, their parameter files and start conditions come from ``panto run``'s own
plan (``panto_ros.run.plan.plan_from_launch_arguments`` -> ``plan_run``), so the two
cannot drift: every argument left empty keeps config/hil.yaml's value (or that of
``config:=FILE``), every value is checked before any node starts, and the nodes
discover peers on this host only unless ``network:=true``. The end is ``panto run``'s
too: pantograph_sim exits after ``duration`` (with ``rig:=FILE``: rig_bridge, after
its run or a trip), then the catenary is stopped, then the monitor (it writes the
report) and the recorder (it closes the bag). A node that exits on its own stops the
launch. ``sim:=false`` starts everything but the simulated pantograph, for a real rig
on the same topics (Ctrl-C then ends it); with ``rig:=FILE`` everything but
virtual_rig: rig_bridge waits for the rig's own hardware topics, as ``panto run --rig
FILE --hardware external``. Once every node has exited the report and panto run's exit
code (``panto_ros.run.outcome.conclude``) are printed, and ``ros2 launch`` exits with that code
(panto_ros.launch_exit: launch alone can only exit 1). Ctrl-C: 130, whatever the order
in which launch sees the nodes' exits (``_LaunchRun._ending``); a trip 3 or 7; 0 with
``sim:=false`` and no rig, or when the run had reached its end before.

Example: ``ros2 launch panto_ros panto_ros.launch.py mode:=lockstep duration:=5.0
bag:=/tmp/run1``. ``ros2 launch panto_ros panto_ros.launch.py --show-args`` lists the
arguments.
"""

import atexit
import os
from pathlib import Path
import shutil
import signal
import tempfile

from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit, OnShutdown
from launch.events import Shutdown, matches_action
from launch.events.process import SignalProcess
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from panto_ros import launch_exit
from panto_ros.physics.params import ConfigError
from panto_ros.run.config import LAUNCH_ARGUMENTS
from panto_ros.run.exits import RIG_EXITS, Outcome
from panto_ros.run.outcome import conclude as conclude_run
from panto_ros.run.outcome import read_json
from panto_ros.run.plan import RIG_FINISHER, plan_from_launch_arguments

#: Set in the nodes' environment unless the user set them (as ``panto run`` does).
NODE_ENV_DEFAULTS = {'OPENBLAS_NUM_THREADS': '1', 'PYTHONUNBUFFERED': '1'}


def _nodes(context, *args, **kwargs):
    """Plan the run from the launch arguments; return its nodes and their exit handlers."""
    values, flags = _arguments(context)
    launch_exit.set_exit(0, '')
    workdir = Path(tempfile.mkdtemp(prefix='panto_launch_'))
    atexit.register(shutil.rmtree, workdir, True)  # the generated parameter files
    plan = plan_from_launch_arguments(values, workdir)
    nodes = _launch_nodes(plan, flags['sim'])
    print(f'[panto_ros.launch] {plan.mode}, {plan.steps} steps; {plan.discovery}; bag '
          f'{plan.bag if plan.record else "(not recorded)"}', flush=True)
    for note in plan.notes:
        print(f'[panto_ros.launch] {note}', flush=True)
    return list(nodes.values()) + _LaunchRun(plan, nodes, flags['allow_degraded']).handlers()


def _arguments(context) -> tuple[dict[str, str], dict[str, bool]]:
    """Return the run config's launch argument texts and the flags sim, allow_degraded."""
    values = {name: LaunchConfiguration(name).perform(context)
              for name in LAUNCH_ARGUMENTS}
    flags = {}
    for name in ('sim', 'allow_degraded'):
        text = LaunchConfiguration(name).perform(context).strip().lower()
        if text not in ('true', 'false'):
            raise ConfigError(f'launch argument {name}:={text} must be true or false')
        flags[name] = text == 'true'
    if not flags['sim'] and values.get('rig', '').strip():
        values['hardware'] = 'external'  # the rig's own drivers: no virtual_rig
    return values, flags


def _launch_nodes(plan, sim: bool) -> dict:
    """Return the plan's processes as launch_ros Nodes (``sim`` false: no pantograph_sim)."""
    env = {k: v for k, v in NODE_ENV_DEFAULTS.items() if k not in os.environ}
    nodes = {}
    for spec in plan.nodes:
        if spec.node == 'pantograph_sim' and not sim:
            continue  # sim:=false: a rig on the same topics stands in for it
        namespace, remaps = _ros_args(spec.ros_args)
        nodes[spec.name] = Node(
            package='panto_ros', executable=spec.node, name=spec.node,
            namespace=namespace, remappings=remaps, output='screen',
            parameters=[str(f) for f in spec.params_files],
            additional_env={**env, **spec.env})
    return nodes


class _LaunchRun:
    """panto run's stop order and end under launch: who exited, what that means, the code."""

    def __init__(self, plan, nodes: dict, allow_degraded: bool):
        self.plan, self.nodes, self.allow_degraded = plan, nodes, allow_degraded
        self.finishers = {n for n in plan.finishers if n in nodes}
        self.stopping, self.exited, self.shutdown, self.own_exits = set(), {}, [], []
        # panto run's stop order: each group gets SIGINT once the one before has exited.
        groups = [(g,) if isinstance(g, str) else tuple(g) for g in plan.stop_order]
        self.groups = [g for g in groups if any(n in nodes for n in g)]  # sim:=false

    def handlers(self) -> list:
        """Return the launch event handlers: each node's exit, and launch's shutdown."""
        out = [RegisterEventHandler(OnProcessExit(target_action=action,
                                                  on_exit=self._on_exit(name)))
               for name, action in self.nodes.items()]
        out.append(RegisterEventHandler(OnShutdown(on_shutdown=self._on_shutdown)))
        return out

    def _sigint(self, names):
        self.stopping.update(names)
        return [EmitEvent(event=SignalProcess(signal_number=signal.SIGINT,
                                              process_matcher=matches_action(self.nodes[n])))
                for n in names if n in self.nodes and n not in self.exited]

    def _ends_run(self, name, code) -> bool:
        """Whether a node's own exit is the end of the run (not a death)."""
        return name in self.finishers and (code == 0 or (
            name == RIG_FINISHER and code in RIG_EXITS))

    def _on_exit(self, name):
        def handler(event, context):
            return self._exit(name, event.returncode, context)
        return handler

    def _exit(self, name, code, context):
        self.exited[name] = code
        # A node's own exit, unless launch is already stopping it or every node. On Ctrl-C
        # the nodes get the terminal's SIGINT too, and launch may handle a node's exit
        # before its own Shutdown: _ending sorts those out once every node has exited.
        own = name not in self.stopping and not self.shutdown and not context.is_shutdown
        if own or (name == RIG_FINISHER and code in RIG_EXITS):
            # (rig_bridge exits 3 or 7 only once a trip's park has ended, never because
            # it was stopped: its trip is the run's end whichever exit launch saw first.)
            self.own_exits.append((name, code))
        if all(n in self.exited for n in self.nodes):
            return self._conclude()
        if self.shutdown or context.is_shutdown:
            return None  # launch is stopping every node itself: no second SIGINT
        if own and not self._ends_run(name, code):
            return [EmitEvent(event=Shutdown(reason=f'{name} exited on its own '
                                             f'(exit code {code})'))]
        actions = []
        for group, following in zip(self.groups, self.groups[1:]):
            if name in group and all(n in self.exited for n in group if n in self.nodes):
                self.stopping.update(group)
                actions += self._sigint(following)
        return actions

    def _ending(self):
        """Return how the run ended: (outcome, node, its exit code, signal).

        On Ctrl-C every node takes the terminal's SIGINT as launch does, and launch may
        handle a node's exit before its own Shutdown (seen first, a monitor's exit 0
        looked like a death, exit 1, and pantograph_sim's like the end of the run, exit 0).
        So the end does not follow the order of the exits:

        - the first own exit (handled before launch stopped that node or every node)
          with a non-zero code decides: rig_bridge's 3 or 7 a trip (TRIPPED, whatever
          the order: it exits so only once a trip's park has ended), any other a death.
          When launch's first Shutdown was the Ctrl-C's, only a trip counts (another
          failure is said as a node that failed on stop);
        - an exit 0 is never a death: it is a finisher's end when its report says it
          ran to its end (``interrupted`` false), else a stop by a signal;
        - so the run is FINISHED if every finisher ran to its end (with no finisher,
          ``sim:=false`` without a rig, Ctrl-C is the normal end), else INTERRUPTED:
          exit 130 (``panto run``'s code for Ctrl-C).
        """
        ctrl_c = bool(self.shutdown) and getattr(self.shutdown[0], 'due_to_sigint', False)
        ends = [(n, c) for n, c in self.own_exits if c != 0 and (
            not ctrl_c or (n == RIG_FINISHER and c in RIG_EXITS))]
        if ends:
            name, code = ends[0]
            if self._ends_run(name, code):
                return Outcome.TRIPPED, name, code, None
            return Outcome.DIED, name, code, None
        ran = [n for n in sorted(self.finishers) if self._ran_to_end(n, ctrl_c)]
        if len(ran) == len(self.finishers):
            return Outcome.FINISHED, (ran[0] if ran else None), (0 if ran else None), None
        sigint = any(getattr(e, 'due_to_sigint', False) for e in self.shutdown)
        return Outcome.INTERRUPTED, None, None, signal.SIGINT if sigint else None

    def _ran_to_end(self, name: str, ctrl_c: bool) -> bool:
        """Whether finisher ``name`` exited 0 at the end of its run, not on a signal.

        Its report says so (``interrupted``); without one, whether launch handled its
        exit as its own (no Ctrl-C: then the order is not in doubt).
        """
        if self.exited.get(name) != 0:
            return False
        path = self.plan.node(name).parameters.get('report_path')
        report = read_json(Path(path)) if path else None
        if isinstance(report, dict) and 'interrupted' in report:
            return report['interrupted'] is False
        return not ctrl_c and (name, 0) in self.own_exits

    def _conclude(self):
        """End as panto run does: the reports, the exit code (conclude_run), printed."""
        from panto_ros.commands.run import print_results, print_rig
        outcome, name, code, sig = self._ending()
        said = []

        def say(text):
            said.append(text)
            print(f'[panto_ros.launch] {text}', flush=True)

        plan = self.plan
        end = conclude_run(plan, outcome, name, code, self.exited, say, sig=sig,
                           allow_degraded=self.allow_degraded)
        print_results(plan, loop=end.loop_report, report=end.report)
        if plan.rig_report_path is not None:
            print_rig(plan, end.rig_report)
        text = said[0] if said else 'finished'
        print(f'[panto_ros.launch] exit {end.code} (as panto run): {text}', flush=True)
        launch_exit.set_exit(end.code, text)
        if end.code:
            # launch's only way to a non-zero exit (1); ros2 launch then exits with
            # end.code through panto_ros.launch_exit.ExitCode.
            raise launch_exit.LaunchExit(end.code, text)
        return None

    def _on_shutdown(self, event, context):
        self.shutdown.append(event)  # Ctrl-C or a failure: launch stops every node itself


def _ros_args(args: list[str]) -> tuple[str, list[tuple[str, str]]]:
    """Split the plan's ``--ros-args`` remaps into launch_ros's namespace and remappings."""
    namespace, remaps = '', []
    for flag, rule in zip(args[::2], args[1::2]):
        if flag not in ('-r', '--remap'):
            raise ConfigError(f'launch file: unexpected ros argument {flag} {rule}')
        src, dst = rule.split(':=', 1)
        if src == '__ns':
            namespace = dst
        else:
            remaps.append((src, dst))
    return namespace, remaps


def generate_launch_description():
    """Declare the arguments (the run config's fields) and plan the nodes from them."""
    args = [DeclareLaunchArgument(name, default_value='', description=text + ' (empty: '
                                  "the run config's value)")
            for name, text in LAUNCH_ARGUMENTS.items()]
    args.append(DeclareLaunchArgument(
        'sim', default_value='true',
        description='false: no pantograph_sim; with rig:=FILE no virtual_rig either (the '
                    "rig's own drivers publish its hardware topics)"))
    args.append(DeclareLaunchArgument(
        'allow_degraded', default_value='false',
        description='true: exit 0 even when the verdict is degraded (panto run '
                    '--allow-degraded)'))
    return LaunchDescription(args + [OpaqueFunction(function=_nodes)])
