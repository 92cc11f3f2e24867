"""The HIL loop for users of a full ROS 2 install: ``ros2 launch panto_ros panto_ros.launch.py``.

The nodes, their parameter files and start conditions come from ``panto run``'s own
plan (``panto_ros.launcher.plan_from_launch_arguments`` -> ``plan_run``), so the two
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
code (``launcher.conclude``) are printed, and ``ros2 launch`` exits with that code
(panto_ros.launch_exit: launch alone can only exit 1).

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
from panto_ros import launch_exit, launcher

#: Set in the nodes' environment unless the user set them (as ``panto run`` does).
NODE_ENV_DEFAULTS = {'OPENBLAS_NUM_THREADS': '1', 'PYTHONUNBUFFERED': '1'}


def _nodes(context, *args, **kwargs):
    """Plan the run from the launch arguments and return its nodes and stop order."""
    values = {name: LaunchConfiguration(name).perform(context)
              for name in launcher.LAUNCH_ARGUMENTS}
    flags = {}
    for name in ('sim', 'allow_degraded'):
        text = LaunchConfiguration(name).perform(context).strip().lower()
        if text not in ('true', 'false'):
            raise launcher.ConfigError(f'launch argument {name}:={text} must be true or false')
        flags[name] = text == 'true'
    sim = flags['sim']
    if not sim and values.get('rig', '').strip():
        values['hardware'] = 'external'  # the rig's own drivers: no virtual_rig
    launch_exit.set_exit(0, '')
    workdir = Path(tempfile.mkdtemp(prefix='panto_launch_'))
    atexit.register(shutil.rmtree, workdir, True)  # the generated parameter files
    plan = launcher.plan_from_launch_arguments(values, workdir)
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
    finishers = {n for n in plan.finishers if n in nodes}
    print(f'[panto_ros.launch] {plan.mode}, {plan.steps} steps; {plan.discovery}; bag '
          f'{plan.bag if plan.record else "(not recorded)"}', flush=True)
    for note in plan.notes:
        print(f'[panto_ros.launch] {note}', flush=True)
    stopping, exited, shutdown, own_exits = set(), {}, [], []

    def sigint(names):
        stopping.update(names)
        return [EmitEvent(event=SignalProcess(signal_number=signal.SIGINT,
                                              process_matcher=matches_action(nodes[n])))
                for n in names if n in nodes and n not in exited]

    # panto run's stop order: each group gets SIGINT once the one before has exited.
    groups = [(g,) if isinstance(g, str) else tuple(g) for g in plan.stop_order]
    groups = [g for g in groups if any(n in nodes for n in g)]  # sim:=false drops some

    def ends_run(name, code):
        """Whether a node's own exit is the end of the run (not a death)."""
        return name in finishers and (code == 0 or (
            name == launcher.RIG_FINISHER and code in launcher.RIG_EXITS))

    def on_exit(name):
        def handler(event, context):
            exited[name] = event.returncode
            # A node's own exit, unless launch is already stopping every node (Ctrl-C:
            # the nodes get the terminal's SIGINT too, maybe before launch's Shutdown).
            own = name not in stopping and not shutdown and not context.is_shutdown
            if own:
                own_exits.append((name, event.returncode))
            if all(n in exited for n in nodes):
                return conclude()
            if shutdown or context.is_shutdown:
                return None  # launch is stopping every node itself: no second SIGINT
            if own and not ends_run(name, event.returncode):
                return [EmitEvent(event=Shutdown(reason=f'{name} exited on its own '
                                                 f'(exit code {event.returncode})'))]
            actions = []
            for group, following in zip(groups, groups[1:]):
                if name in group and all(n in exited for n in group if n in nodes):
                    stopping.update(group)
                    actions += sigint(following)
            return actions
        return handler

    def conclude():
        """End as panto run does: the reports, the exit code (launcher.conclude), printed."""
        from panto_ros.commands.run import print_results, print_rig
        # The exit that ended the run: the first that was not a finisher's normal end.
        ends = [e for e in own_exits if not (ends_run(*e) and e[1] == 0)] or own_exits
        name, code = ends[0] if ends else (None, None)
        sig = None
        if name is None:
            interrupted = any(getattr(e, 'due_to_sigint', False) for e in shutdown)
            # With no finisher (sim:=false without a rig) Ctrl-C is the end of the run.
            outcome = launcher.Outcome.INTERRUPTED if interrupted and finishers else \
                launcher.Outcome.FINISHED
            sig = signal.SIGINT if outcome is launcher.Outcome.INTERRUPTED else None
        elif ends_run(name, code) and code == 0:
            outcome = launcher.Outcome.FINISHED
        elif ends_run(name, code):
            outcome = launcher.Outcome.TRIPPED
        else:
            outcome = launcher.Outcome.DIED
        said = []

        def say(text):
            said.append(text)
            print(f'[panto_ros.launch] {text}', flush=True)

        end = launcher.conclude(plan, outcome, name, code, exited, say, sig=sig,
                                allow_degraded=flags['allow_degraded'])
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

    def on_shutdown(event, context):
        shutdown.append(event)  # Ctrl-C or a failure: launch stops every node itself

    handlers = [RegisterEventHandler(OnProcessExit(target_action=action,
                                                   on_exit=on_exit(name)))
                for name, action in nodes.items()]
    handlers.append(RegisterEventHandler(OnShutdown(on_shutdown=on_shutdown)))
    return list(nodes.values()) + handlers


def _ros_args(args: list[str]) -> tuple[str, list[tuple[str, str]]]:
    """Split the plan's ``--ros-args`` remaps into launch_ros's namespace and remappings."""
    namespace, remaps = '', []
    for flag, rule in zip(args[::2], args[1::2]):
        if flag not in ('-r', '--remap'):
            raise launcher.ConfigError(f'launch file: unexpected ros argument {flag} {rule}')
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
            for name, text in launcher.LAUNCH_ARGUMENTS.items()]
    args.append(DeclareLaunchArgument(
        'sim', default_value='true',
        description='false: no pantograph_sim; with rig:=FILE no virtual_rig either (the '
                    "rig's own drivers publish its hardware topics)"))
    args.append(DeclareLaunchArgument(
        'allow_degraded', default_value='false',
        description='true: exit 0 even when the verdict is degraded (panto run '
                    '--allow-degraded)'))
    return LaunchDescription(args + [OpaqueFunction(function=_nodes)])
