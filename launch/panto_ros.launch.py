"""The HIL loop for users of a full ROS 2 install: ``ros2 launch panto_ros panto_ros.launch.py``.

The nodes, their parameter files and start conditions come from ``panto run``'s own
plan (``panto_ros.launcher.plan_from_launch_arguments`` -> ``plan_run``), so the two
cannot drift: every argument left empty keeps config/hil.yaml's value (or that of
``config:=FILE``), every value is checked before any node starts, and the nodes
discover peers on this host only unless ``network:=true``. The end is ``panto run``'s
too: pantograph_sim exits after ``duration``, then the catenary is stopped, then the
monitor (it writes the report, printed here) and the recorder (it closes the bag).
A node that exits on its own stops the launch. ``sim:=false`` starts everything but
the simulated pantograph, for a real rig on the same topics; Ctrl-C then ends it.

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
from panto_ros import launcher

#: Set in the nodes' environment unless the user set them (as ``panto run`` does).
NODE_ENV_DEFAULTS = {'OPENBLAS_NUM_THREADS': '1', 'PYTHONUNBUFFERED': '1'}


def _nodes(context, *args, **kwargs):
    """Plan the run from the launch arguments and return its nodes and stop order."""
    values = {name: LaunchConfiguration(name).perform(context)
              for name in launcher.LAUNCH_ARGUMENTS}
    sim = LaunchConfiguration('sim').perform(context).strip().lower()
    if sim not in ('true', 'false'):
        raise launcher.ConfigError(f'launch argument sim:={sim} must be true or false')
    sim = sim == 'true'
    workdir = Path(tempfile.mkdtemp(prefix='panto_launch_'))
    atexit.register(shutil.rmtree, workdir, True)  # the generated parameter files
    plan = launcher.plan_from_launch_arguments(values, workdir)
    env = {k: v for k, v in NODE_ENV_DEFAULTS.items() if k not in os.environ}
    # sim:=false leaves out what stands in for the pantograph: pantograph_sim, or with
    # rig:=... the virtual rig (the real one answers rig_bridge on the same topics).
    stand_ins = ('pantograph_sim', 'virtual_rig')
    nodes = {}
    for spec in plan.nodes:
        if spec.node in stand_ins and not sim:
            continue
        namespace, remaps = _ros_args(spec.ros_args)
        nodes[spec.name] = Node(
            package='panto_ros', executable=spec.node, name=spec.node,
            namespace=namespace, remappings=remaps, output='screen',
            parameters=[str(f) for f in spec.params_files],
            additional_env={**env, **spec.env})
    finishers = {n for n in plan.finishers if n in nodes}
    print(f'[panto_ros.launch] {plan.mode}, {plan.steps} steps; {plan.discovery}; bag '
          f'{plan.bag if plan.record else "(not recorded)"}', flush=True)
    stopping, exited, shutdown = set(), set(), []

    def sigint(names):
        stopping.update(names)
        return [EmitEvent(event=SignalProcess(signal_number=signal.SIGINT,
                                              process_matcher=matches_action(nodes[n])))
                for n in names if n in nodes and n not in exited]

    # panto run's stop order: each group gets SIGINT once the one before has exited.
    groups = [(g,) if isinstance(g, str) else tuple(g) for g in plan.stop_order]
    groups = [g for g in groups if any(n in nodes for n in g)]  # sim:=false drops some

    def on_exit(name):
        def handler(event, context):
            exited.add(name)
            monitors = [n for n in nodes if n.startswith('quality_monitor')]
            if name in monitors and all(n in exited for n in monitors):
                from panto_ros.commands.run import print_results
                if plan.pantographs > 1:
                    launcher.combine_reports(plan)
                print_results(plan)
            if shutdown:  # launch is stopping every node itself: no second SIGINT
                return None
            if name not in stopping and not (name in finishers and event.returncode == 0):
                return [EmitEvent(event=Shutdown(reason=f'{name} exited on its own '
                                                 f'(exit code {event.returncode})'))]
            actions = []
            for group, following in zip(groups, groups[1:]):
                if name in group and all(n in exited for n in group if n in nodes):
                    stopping.update(group)
                    actions += sigint(following)
            return actions
        return handler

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
        description='false: do not start pantograph_sim (a rig publishes contact_force)'))
    return LaunchDescription(args + [OpaqueFunction(function=_nodes)])
