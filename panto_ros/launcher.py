"""``panto run``'s engine: the HIL loop as four OS processes, their signals and exit codes.

Config (``load_run_config``, ``apply_overrides``): config/hil.yaml, a run config file,
command-line options or launch arguments, every value checked against one table
(``FIELDS``) whose errors name the option or key.

Plan (``plan_run``): a run config becomes, per node, the shipped ROS parameter file
config/params/<node>.yaml plus a generated file with the run's own values; each node
gets both with ``--ros-args --params-file`` (the later file wins). Before anything
starts or is written, the plan loads both model configs and checks every node's
merged parameters against the node's parameter table (panto_ros.nodes.params), so a
configuration error never half-runs. The plan also sets the start conditions so that
no sample is lost (pantograph_sim waits until contact_force is matched by the
catenary, the monitor and the recorder, and panhead/state and /clock by the recorder;
the catenary holds its t0 answer until train/odometry and wire/excitation are matched
likewise) and the discovery range of the nodes: this host only unless ``network``.
``launch/panto_ros.launch.py`` starts the same plan, so the two cannot drift.

Processes (``Launcher``): each node is ``sys.executable -m panto_ros.nodes.<node>``
with the parent's whole environment (the ROS wheels' LD_LIBRARY_PATH bootstrap must
survive; PLATFORM.md), OPENBLAS_NUM_THREADS=1 unless set (small per-step solves are
several times faster single-threaded on 2 cores), in its own session so that a Ctrl-C
in the terminal reaches the launcher alone and the nodes are stopped in order, and
with PR_SET_PDEATHSIG so a killed launcher leaves no orphans.

A run (``run(plan) -> RunOutcome``): pantograph_sim exits 0 by itself after
``duration``; then the catenary is stopped (SIGINT; it waits until its last samples are
acknowledged), then the monitor (it writes quality_report.json) and the recorder (it
closes the bag). SIGINT or SIGTERM stops the simulation first, then the same order.
A node that exits on its own before that is a failure: the others are stopped the
same way (so the bag is still closed cleanly). A node that does not stop within
``stop_timeout`` after SIGINT gets SIGTERM, then SIGKILL. Exit codes: 0 finished,
1 a node died or failed or the run timed out, 2 configuration error (raised as
ConfigError before the run), 3 the rig's envelope tripped (runs with ``rig``: the rig
parked, the trip and its cause are in the bag's rig/status and in rig_report.json),
130 SIGINT (Ctrl-C), 143 SIGTERM (128 + the signal, the shell convention, so a
supervisor can tell its own stop from a user's Ctrl-C).

With ``rig`` (``panto run --rig virtual``), virtual_rig and rig_bridge take
pantograph_sim's place: the bridge configures and activates itself (tare, ramp in),
runs ``duration`` of closed loop, ramps out, parks and exits; a trip parks and exits 3.
``start(plan)`` runs the same in a background thread and returns a RunHandle.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
import enum
import importlib.util
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Mapping

import yaml

from panto_ros import config as model_config
from panto_ros.nodes import params as node_params
from panto_ros.physics.params import ConfigError, ParamReader

NODE_MODULES = {
    'recorder': 'panto_ros.nodes.recorder',
    'quality_monitor': 'panto_ros.nodes.quality_monitor',
    'catenary': 'panto_ros.nodes.catenary',
    'pantograph_sim': 'panto_ros.nodes.pantograph_sim',
    'virtual_rig': 'panto_ros.nodes.virtual_rig',
    'rig_bridge': 'panto_ros.nodes.rig_bridge',
}
#: Start order (listeners first) and stop order after the simulation is done.
START_ORDER = ('recorder', 'quality_monitor', 'catenary', 'pantograph_sim')
STOP_ORDER = ('pantograph_sim', 'catenary', ('quality_monitor', 'recorder'))
#: The node whose own exit (0, after ``duration``) ends a run.
FINISHER = 'pantograph_sim'
#: With a rig (``rig``: ``panto run --rig virtual``): the virtual rig and the rig bridge
#: take pantograph_sim's place, and the bridge's exit ends the run.
RIG_START_ORDER = ('recorder', 'quality_monitor', 'catenary', 'virtual_rig', 'rig_bridge')
RIG_STOP_ORDER = ('rig_bridge', 'virtual_rig', 'catenary', ('quality_monitor', 'recorder'))
RIG_FINISHER = 'rig_bridge'
DEFAULT_RUN_CONFIG = 'hil.yaml'
MODES = node_params.MODES
#: Train speed (km/h): the range every node that takes a speed accepts.
SPEED_KMH_MAX = node_params.SPEED_KMH_RANGE[1]
#: Loop rate (Hz), the range both ends of the loop accept.
RATE_HZ_RANGE = node_params.RATE_HZ_RANGE

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_CONFIG = 2
#: The rig's safety envelope tripped (or its e-stop was pressed); the rig parked.
EXIT_TRIPPED = 3
EXIT_SIGINT = 128 + signal.SIGINT    # 130
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143

#: RunConfig field -> (type, limits). The one table behind the run config file, the
#: command-line options and the launch arguments. ``duration`` and ``bag`` may be None.
FIELDS: dict[str, tuple[type, dict]] = {}


def _limits(node: str, param: str, **extra) -> dict:
    """Return a node parameter's range as FIELDS limits, so the run and the node agree."""
    lo, hi = node_params.TABLES[node][param].range
    return {'minimum': lo, 'maximum': hi, **extra}


FIELDS.update({
    'pantograph': (str, {}),
    'catenary': (str, {}),
    # A run needs a moving train: 0 (the node's "model default") is refused here.
    'speed_kmh': (float, {'positive': True, 'maximum': SPEED_KMH_MAX}),
    'mode': (str, {'choices': MODES}),
    'rate_hz': (float, {'minimum': RATE_HZ_RANGE[0], 'maximum': RATE_HZ_RANGE[1]}),
    'substeps': (int, _limits('pantograph_sim', 'substeps')),
    'duration': (float, {'positive': True,
                         'maximum': _limits('pantograph_sim', 'duration_s')['maximum']}),
    'start_position': (float, {'nonneg': True,
                               'maximum': _limits('catenary', 'start_position')['maximum']}),
    'limit_profile': (str, {'choices': node_params.LIMIT_PROFILES}),
    'watchdog_s': (float, _limits('pantograph_sim', 'watchdog_s')),
    'watchdog_action': (str, {'choices': node_params.WATCHDOG_ACTIONS}),
    'realtime_priority': (int, {'minimum': 0, 'maximum': 99}),
    'record': (bool, {}),
    'bag': (str, {}),
    'overwrite': (bool, {}),
    'start_timeout': (float, {'positive': True, 'maximum': _limits(
        'pantograph_sim', 'start_timeout_s')['maximum']}),
    'network': (bool, {}),
    'rig': (str, {}),
})
_OPTIONAL = ('duration', 'bag', 'rig')


@dataclass
class RunConfig:
    """Everything a run needs beyond the shipped node parameter files."""

    pantograph: str = 'en50318_reference'
    catenary: str = 'simple'
    speed_kmh: float = 250.0
    mode: str = 'realtime'
    rate_hz: float = 1000.0
    substeps: int = 4
    duration: float | None = None
    start_position: float = 0.0
    limit_profile: str = 'en50367'
    watchdog_s: float = 0.05
    watchdog_action: str = 'zero_command'
    realtime_priority: int = 10
    record: bool = True
    bag: str | None = None
    overwrite: bool = False
    start_timeout: float = 120.0
    network: bool = False  # False: DDS discovery on this host only
    rig: str | None = None  # rig config (config/rigs): the virtual rig in the loop
    params: dict = field(default_factory=dict)  # extra ROS parameters per node


def check_value(name: str, value: Any, label: str | None = None) -> Any:
    """Check one RunConfig value against ``FIELDS``; errors name ``label`` (the option).

    Returns the value as its field's type (an int for a float field becomes a float).
    """
    label = label or name
    kind, lim = FIELDS[name]
    if value is None and name in _OPTIONAL:
        return None
    if kind is float or kind is int:
        ok = not isinstance(value, bool) and isinstance(value, (int, float) if kind is float
                                                         else int)
        if not ok:
            raise ConfigError(f'{label} must be {"a number" if kind is float else "an integer"}'
                              f', got {value!r}')
        value = kind(value)
        if not math.isfinite(value):
            raise ConfigError(f'{label} must be a finite number, got {value!r}')
        lo = 0 if lim.get('positive') or lim.get('nonneg') else lim.get('minimum')
        hi = lim.get('maximum')
        low_ok = lo is None or (value > lo if lim.get('positive') else value >= lo)
        if not (low_ok and (hi is None or value <= hi)):
            left = '(' if lim.get('positive') else '['
            if hi is None:
                want = f'> {lo:g}' if lim.get('positive') else f'>= {lo:g}'
            else:
                want = f'in {left}{lo:g}, {hi:g}]'
            raise ConfigError(f'{label} must be {want}, got {value:g}')
        return value
    if not isinstance(value, kind):
        what = 'true or false' if kind is bool else 'a string'
        raise ConfigError(f'{label} must be {what}, got {value!r}')
    if lim.get('choices') and value not in lim['choices']:
        raise ConfigError(f'{label} must be one of {", ".join(lim["choices"])}, '
                          f'got {value!r}')
    return value


def parse_value(name: str, text: str, label: str | None = None) -> Any:
    """Parse a launch argument's text as field ``name`` and check it."""
    label = label or name
    kind = FIELDS[name][0]
    text = text.strip()
    if kind is bool:
        if text.lower() not in ('true', 'false'):
            raise ConfigError(f'{label} must be true or false, got {text!r}')
        return text.lower() == 'true'
    if kind in (float, int):
        try:
            value = kind(text)
        except ValueError:
            raise ConfigError(f'{label} must be {"a number" if kind is float else "an integer"}'
                              f', got {text!r}') from None
        return check_value(name, value, label)
    return check_value(name, text, label)


def check_run_config(cfg: RunConfig) -> RunConfig:
    """Check every field of ``cfg`` (errors name the field); return it."""
    for name in FIELDS:
        setattr(cfg, name, check_value(name, getattr(cfg, name)))
    for node in cfg.params:
        if node not in NODE_MODULES:
            raise ConfigError(f'params: unknown node {node!r}; known: {sorted(NODE_MODULES)}')
    return cfg


def apply_overrides(cfg: RunConfig, values: Mapping[str, Any],
                    labels: Mapping[str, str] | None = None) -> RunConfig:
    """Set ``values`` (field -> value; None: keep) on ``cfg``, each checked.

    ``labels`` names each field as the user wrote it (``--speed``) in the errors.
    """
    for name, value in values.items():
        if name not in FIELDS:
            raise ConfigError(f'unknown run setting {name!r}; known: {", ".join(FIELDS)}')
        if value is not None:
            setattr(cfg, name, check_value(name, value, (labels or {}).get(name, name)))
    return cfg


def load_run_config(path: str | os.PathLike | None = None) -> RunConfig:
    """Read a run config (default: the shipped config/hil.yaml); errors name the key."""
    if path is None:
        path = model_config.config_dir() / DEFAULT_RUN_CONFIG
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f'{path}: no such run config')
    p = ParamReader(model_config.read_yaml(path), str(path))
    values = {name: check_value(name, p.data[name], f'{path}: {name!r}')
              for name in FIELDS if p.has(name)}
    params = dict(p.section('params', {}).data)
    p.done()
    for node, extra in params.items():
        if node not in NODE_MODULES:
            raise ConfigError(f'{path}: params: unknown node {node!r}; known: '
                              f'{sorted(NODE_MODULES)}')
        if not isinstance(extra, dict):
            raise ConfigError(f'{path}: params: {node}: expected a mapping of parameters, '
                              f'got {extra!r}')
    return RunConfig(**values, params=params)


@dataclass
class NodeSpec:
    """One node process: module, parameter files, its share of the run."""

    name: str
    module: str
    params_files: list[Path]
    parameters: dict
    env: dict = field(default_factory=dict)  # added to the launcher's environment

    def argv(self) -> list[str]:
        """Command line of the process."""
        out = [sys.executable, '-m', self.module, '--ros-args']
        for f in self.params_files:
            out += ['--params-file', str(f)]
        return out


@dataclass
class RunPlan:
    """The processes of a run and where its results go."""

    nodes: list[NodeSpec]
    bag: Path
    steps: int
    duration: float
    mode: str
    line_length: float
    report_path: Path
    loop_report_path: Path
    record: bool = True
    start_timeout: float = 120.0
    discovery: str = ''  # how far the nodes' DDS discovery reaches, in words
    finisher: str = FINISHER  # the node whose exit 0 ends the run
    stop_order: tuple = STOP_ORDER
    rig_report_path: Path | None = None  # rig_bridge's report (runs with a rig)

    def default_timeout(self) -> float:
        """Wall-clock limit of the whole run: the duration plus start and stop slack."""
        if self.mode == 'realtime':
            return self.duration + self.start_timeout + 30.0
        # Lockstep speed depends on the machine: allow 20 wall seconds per simulated one.
        return 20.0 * self.duration + self.start_timeout + 30.0

    def node(self, name: str) -> NodeSpec:
        """Return the spec of node ``name``."""
        for spec in self.nodes:
            if spec.name == name:
                return spec
        raise KeyError(name)


def steps_for(cfg: RunConfig, line_length: float) -> tuple[int, float]:
    """Return the step count and simulated duration; refuse a run past the line's end."""
    check_value('speed_kmh', cfg.speed_kmh)
    check_value('rate_hz', cfg.rate_hz)
    speed = cfg.speed_kmh / 3.6
    room = line_length - cfg.start_position
    if room <= 0:
        raise ConfigError(f'start_position {cfg.start_position:g} m is not on the line '
                          f'({line_length:g} m long)')
    max_steps = int(math.floor(room / (speed * (1.0 / cfg.rate_hz)) + 1e-9))
    if cfg.duration is None:
        steps = max_steps
    else:
        steps = int(round(cfg.duration * cfg.rate_hz))
        if steps > max_steps:
            raise ConfigError(
                f'duration {cfg.duration:g} s at {cfg.speed_kmh:g} km/h would run '
                f'{cfg.duration * speed:.1f} m, past the end of the line ({room:.1f} m from '
                f'{cfg.start_position:g} m); at most {max_steps / cfg.rate_hz:.3f} s')
    if steps < 1:
        raise ConfigError(f'duration {cfg.duration!r} s is shorter than one step')
    return steps, steps / cfg.rate_hz


def discovery_env(network: bool, environ: Mapping[str, str] | None = None
                  ) -> tuple[dict, str]:
    """Return the nodes' discovery environment and a sentence saying what it allows.

    Without ``network`` the nodes discover peers on this host only
    (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, no static peers): nothing on the LAN can
    publish commands or set parameters. With ``network`` the caller's environment
    decides (the ROS default is SUBNET: multicast discovery on the LAN).
    """
    environ = os.environ if environ is None else environ
    domain = environ.get('ROS_DOMAIN_ID') or '0'
    if not network:
        return ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_STATIC_PEERS': ''},
                f'discovery: this host only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, '
                f'ROS_DOMAIN_ID={domain}); --network (network:=true) to reach other hosts')
    rng = environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or 'SUBNET (the default)'
    peers = environ.get('ROS_STATIC_PEERS')
    text = (f'discovery: network (ROS_AUTOMATIC_DISCOVERY_RANGE={rng}, '
            f'ROS_DOMAIN_ID={domain}{", ROS_STATIC_PEERS=" + peers if peers else ""}); '
            'any host that reaches this domain can publish commands and set parameters')
    return {}, text


def _shipped_parameters(path: Path, node: str) -> dict:
    """Return the ros__parameters of ``node`` in a shipped parameter file."""
    data = model_config.read_yaml(path) or {}
    section = data.get(node) or data.get('/**') or {}
    return dict(section.get('ros__parameters') or {})


def check_node_parameters(name: str, values: Mapping[str, Any]) -> list[str]:
    """Check a node's merged parameters against its table (pure data, no rclpy)."""
    return node_params.validate(name, values)


def plan_run(cfg: RunConfig, workdir: Path, *, line_length: float | None = None,
             params_dir: Path | None = None) -> RunPlan:
    """Turn a run config into node processes; writes the generated parameter files.

    Every configuration error (a field out of range, a broken model file, a node
    parameter its table refuses, an existing bag) raises ConfigError here, before any
    node starts and before anything but ``workdir`` is written. ``line_length`` (m)
    skips loading the catenary model (tests); the pantograph model is always loaded.
    """
    check_run_config(cfg)
    model_config.load_pantograph(cfg.pantograph)
    if line_length is None:
        line_length = model_config.load_catenary(cfg.catenary).length
    steps, duration = steps_for(cfg, line_length)
    bag = Path(cfg.bag) if cfg.bag else Path(time.strftime('panto_run_%Y_%m_%d-%H_%M_%S',
                                                           time.gmtime()))
    bag = bag.absolute()
    if cfg.record and bag.exists() and not cfg.overwrite:
        raise ConfigError(f'{bag} exists; choose another --bag or pass --overwrite')
    if params_dir is None:
        params_dir = model_config.config_dir() / 'params'
    record = cfg.record
    if record and importlib.util.find_spec(NODE_MODULES['recorder']) is None:
        raise ConfigError('the recorder node (panto_ros.nodes.recorder) is not installed; '
                          'run with --no-record')
    report = bag / 'quality_report.json'
    loop_report = bag / 'loop_report.json'
    recorded = recorded_topics(cfg.params.get('recorder', {})) if record else (lambda t: False)

    def count(topic: str, others: int) -> str:
        return f'{topic}>={others + (1 if recorded(topic) else 0)}'

    sim_wait = [count('contact_force', 2)]  # catenary and monitor (+ recorder)
    if recorded('/panhead/state'):
        sim_wait.append(count('panhead/state', 0))
    if cfg.mode == 'lockstep' and recorded('/clock'):
        sim_wait.append(count('/clock', 0))
    cat_wait = [count('train/odometry', 1), count('wire/excitation', 1)]
    run_params = {
        'pantograph_sim': {
            'mode': cfg.mode, 'pantograph': cfg.pantograph, 'rate_hz': cfg.rate_hz,
            'speed_kmh': cfg.speed_kmh, 'substeps': cfg.substeps, 'duration_s': duration,
            'watchdog_s': cfg.watchdog_s,
            'watchdog_action': cfg.watchdog_action, 'wait_for': sim_wait,
            'start_timeout_s': cfg.start_timeout, 'report_path': str(loop_report),
        },
        'catenary': {
            'mode': cfg.mode, 'catenary': cfg.catenary, 'speed_kmh': cfg.speed_kmh,
            'start_position': cfg.start_position, 'rate_hz': cfg.rate_hz,
            'wait_for': cat_wait,
        },
        'quality_monitor': {
            'mode': cfg.mode, 'limit_profile': cfg.limit_profile,
            'report_path': str(report), 'print_report': False,
        },
        'recorder': {'bag': str(bag), 'overwrite': bool(cfg.overwrite)},
    }
    if cfg.mode == 'realtime':
        run_params['pantograph_sim']['realtime_priority'] = min(99, cfg.realtime_priority + 1) \
            if cfg.realtime_priority else 0
    start_order, rig_report = START_ORDER, None
    if cfg.rig:
        from panto_ros.physics.rig.config import load_rig
        rig_report = bag / 'rig_report.json'
        start_order = RIG_START_ORDER
        rig_config = load_rig(cfg.rig)
        run_params['catenary']['speed_ramp_m'] = rig_config.speed_ramp
        sim = run_params.pop('pantograph_sim')
        run_params['virtual_rig'] = {
            'mode': cfg.mode, 'rig': cfg.rig, 'pantograph': cfg.pantograph,
            'speed_kmh': cfg.speed_kmh, 'rate_hz': cfg.rate_hz, 'substeps': cfg.substeps,
        }
        del sim
        bridge_wait = [count('contact_force', 2)]  # catenary and monitor (+ recorder)
        if recorded('/rig/status'):
            bridge_wait.append(count('rig/status', 0))
        run_params['rig_bridge'] = {
            'mode': cfg.mode, 'rig': cfg.rig, 'rate_hz': cfg.rate_hz,
            'catenary': cfg.catenary, 'speed_kmh': cfg.speed_kmh,
            'start_position': cfg.start_position, 'duration_s': duration,
            'autostart': True, 'exit_on_trip': True, 'exit_when_parked': True,
            'wait_for': bridge_wait, 'report_path': str(rig_report),
        }
    for node, extra in cfg.params.items():
        if node not in run_params:
            raise ConfigError(f'params: node {node!r} is not part of this run '
                              f'({", ".join(sorted(run_params))})')
        run_params[node].update(extra)
    names = [n for n in start_order if record or n != 'recorder']
    shipped = {n: params_dir / f'{n}.yaml' for n in names}
    errors = []
    for name in names:
        merged = _shipped_parameters(shipped[name], name) if shipped[name].is_file() else {}
        errors += check_node_parameters(name, {**merged, **run_params[name]})
    if errors:
        raise ConfigError('node parameters refused before start:\n  ' + '\n  '.join(errors))
    disc_env, discovery = discovery_env(cfg.network)
    workdir.mkdir(parents=True, exist_ok=True)
    nodes = []
    for name in names:
        files = [shipped[name]] if shipped[name].is_file() else []
        generated = workdir / f'{name}.yaml'
        with open(generated, 'w', encoding='utf-8') as f:
            yaml.safe_dump({name: {'ros__parameters': run_params[name]}}, f,
                           default_flow_style=False, sort_keys=True)
        files.append(generated)
        env = dict(disc_env)
        if cfg.mode == 'realtime' and name in ('pantograph_sim', 'catenary') \
                and cfg.realtime_priority > 0:
            # The whole process (DDS receive threads, executor) at SCHED_FIFO; the tick
            # thread one above (pantograph_sim's realtime_priority parameter).
            env['PANTO_RT_PRIORITY'] = str(cfg.realtime_priority)
        nodes.append(NodeSpec(name, NODE_MODULES[name], files, run_params[name], env))
    return RunPlan(nodes=nodes, bag=bag, steps=steps, duration=duration, mode=cfg.mode,
                   line_length=line_length, report_path=report, loop_report_path=loop_report,
                   record=record, start_timeout=cfg.start_timeout, discovery=discovery,
                   finisher=RIG_FINISHER if cfg.rig else FINISHER,
                   stop_order=RIG_STOP_ORDER if cfg.rig else STOP_ORDER,
                   rig_report_path=rig_report)


#: The launch file's arguments (launch/panto_ros.launch.py): RunConfig fields, each
#: empty by default, which keeps the run config's value (config/hil.yaml or ``config``).
LAUNCH_ARGUMENTS = {
    'config': 'run config file (default: the shipped config/hil.yaml)',
    'mode': 'realtime or lockstep',
    'pantograph': 'pantograph config name or path',
    'catenary': 'catenary config name or path',
    'speed_kmh': 'train speed (km/h)',
    'rate_hz': 'loop rate (Hz)',
    'duration': 'simulated seconds (default: the rest of the line)',
    'bag': 'bag folder written by the recorder (default: panto_run_<UTC time>)',
    'record': 'true: start the recorder',
    'overwrite': 'true: replace an existing bag folder',
    'network': 'true: DDS discovery beyond this host (default: this host only)',
}


def plan_from_launch_arguments(values: Mapping[str, str], workdir: Path) -> RunPlan:
    """Plan a run from launch argument texts (name -> text; empty: the config's value).

    The launch file's path to ``plan_run``: the same checks, defaults and parameters
    as ``panto run``, with errors naming the launch argument.
    """
    values = dict(values)
    cfg = load_run_config(values.pop('config', '') or None)
    unknown = sorted(set(values) - set(FIELDS))
    if unknown:
        raise ConfigError(f'unknown launch argument(s) {unknown}; known: '
                          f'{", ".join(LAUNCH_ARGUMENTS)}')
    apply_overrides(cfg, {name: parse_value(name, text, f'launch argument {name}:={text}')
                          for name, text in values.items() if text.strip()})
    return plan_run(cfg, workdir)


def recorded_topics(params: dict) -> Callable[[str], bool]:
    """Whether the recorder with ``params`` (its ``topics`` and ``exclude``) records a topic."""
    import fnmatch
    only = ['/' + t.lstrip('/') for t in params.get('topics') or [] if t]
    exclude = ['/' + t.lstrip('/') for t in params.get('exclude') or [] if t]

    def wanted(topic: str) -> bool:
        topic = '/' + topic.lstrip('/')
        if only and topic not in only:
            return False
        return not any(topic == e or fnmatch.fnmatchcase(topic, e) for e in exclude)
    return wanted


def child_env(base: dict | None = None) -> dict:
    """Return the parent's whole environment plus what the nodes need."""
    env = dict(os.environ if base is None else base)
    env.setdefault('OPENBLAS_NUM_THREADS', '1')
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    # A source checkout is importable in the children as it is here.
    root = str(Path(__file__).resolve().parent.parent)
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
    #: A run with a rig: the envelope tripped or the e-stop was pressed, and the rig
    #: parked (rig_bridge exited EXIT_TRIPPED); ``panto run`` exits 3.
    TRIPPED = 'tripped'


class NodeProcess:
    """A running node: its process, its last output lines."""

    def __init__(self, spec: NodeSpec, env: dict, echo: Callable[[str], None] | None,
                 log_lines: int = 40):
        self.spec = spec
        self.name = spec.name
        self.tail = collections.deque(maxlen=log_lines)
        self._echo = echo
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
            self.procs[spec.name] = NodeProcess(spec, {**self.env, **spec.env}, echo)

    def _echo_line(self, line: str) -> None:
        with self._lock:
            self.echo(line)

    def exited(self) -> dict[str, int]:
        """Nodes that have exited, with their status."""
        return {n: p.returncode for n, p in self.procs.items() if p.returncode is not None}

    def wait(self, finisher: str, *, timeout: float, interrupted: threading.Event,
             poll: float = 0.05) -> tuple[Outcome, str | None, int | None]:
        """Wait until ``finisher`` exits 0, a node dies, an interrupt, or the timeout.

        Returns (outcome, node, status): ``node`` and ``status`` are the node that exited
        and its exit status (FINISHED, DIED), else None.
        """
        end = time.monotonic() + timeout
        while True:
            # The interrupt first: a SIGTERM to the whole process group (systemd, a
            # container stop) also ends nodes, and that is the interrupt, not a death.
            if interrupted.is_set():
                return Outcome.INTERRUPTED, None, None
            for name, code in self.exited().items():
                if name == finisher and code == 0:
                    return Outcome.FINISHED, name, 0
                return Outcome.DIED, name, code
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


@dataclass
class RunOutcome:
    """What a run did: how it ended, its exit code, the reports it left.

    ``exit_code`` is what ``panto run`` exits with: 0 (FINISHED and every node stopped
    cleanly, the bag written when recording), 1 (DIED, TIMEOUT, a node that failed on
    stop or a missing bag), 130 (INTERRUPTED by SIGINT or the stop event) or 143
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


def _read_json(path: Path):
    import json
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
        env: dict | None = None) -> RunOutcome:
    """Start the plan's nodes, wait for the end of the run, stop them in order.

    Parameters
    ----------
    plan
        From ``plan_run`` (configuration errors were raised there).
    timeout
        Wall-clock limit (s); default ``plan.default_timeout()``.
    echo
        Receives every node output line as ``[node] line``; None: not echoed.
    log
        Receives the launcher's own messages (a node died, interrupted, ...).
    stop
        Setting this event stops the run as SIGINT would (outcome INTERRUPTED, 130).
    handle_signals
        Catch SIGINT and SIGTERM for the duration of the run (main thread only) and
        stop the nodes in order, instead of dying with the launcher.
    on_start
        Called with the Launcher once every process has started (tests use it to
        disturb a running loop).
    stop_timeout
        Seconds a node gets after SIGINT before SIGTERM, then SIGKILL.
    env
        Base environment of the nodes (default: this process's).

    Returns
    -------
    RunOutcome
        How the run ended, the exit code, the reports and the bag.
    """
    timeout = plan.default_timeout() if timeout is None else timeout
    interrupted = stop if stop is not None else threading.Event()
    received: list[int] = []
    launcher = Launcher(plan.nodes, env=env, echo=echo, stop_timeout=stop_timeout)
    previous = {}

    def on_signal(signum, frame):
        received.append(signum)
        interrupted.set()

    if handle_signals and threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    messages: list[str] = []

    def say(text: str) -> None:
        messages.append(text)
        if log is not None:
            log(f'panto run: {text}')
    try:
        launcher.start()
        if on_start is not None:
            on_start(launcher)
        finisher = plan.finisher if any(s.name == plan.finisher for s in plan.nodes) \
            else None
        outcome, node, status = launcher.wait(finisher, timeout=timeout,
                                              interrupted=interrupted)
        if outcome is Outcome.DIED and node == RIG_FINISHER and status == EXIT_TRIPPED:
            outcome = Outcome.TRIPPED
        if outcome in (Outcome.FINISHED, Outcome.TRIPPED):
            codes = launcher.stop(order=plan.stop_order[1:])
        else:
            codes = launcher.stop(order=plan.stop_order)
        sig = received[0] if received else None
        rig_report = _read_json(plan.rig_report_path) if plan.rig_report_path else None
        if outcome is Outcome.TRIPPED:
            trip = (rig_report or {}).get('trips') or [{}]
            say(f'the rig tripped ({trip[0].get("code", "?")}: '
                f'{trip[0].get("reason", "see the rig report")}); the rig parked')
            code = EXIT_TRIPPED
        elif outcome is Outcome.DIED:
            say(f'node {node!r} died ({describe_exit(status)}); stopped the others')
            code = EXIT_FAILED
        elif outcome is Outcome.TIMEOUT:
            say(f'the run did not finish within {timeout:g} s wall time; stopped the nodes')
            code = EXIT_FAILED
        elif outcome is Outcome.INTERRUPTED:
            name = signal.Signals(sig).name if sig else 'stop requested'
            say(f'interrupted ({name}); nodes stopped')
            code = 128 + sig if sig else EXIT_SIGINT
        else:
            code = EXIT_OK
        for n, c in codes.items():
            if c not in (0, None) and n != node:
                say(f'node {n!r} failed on stop ({describe_exit(c)})')
                code = code or EXIT_FAILED
        bag = None
        if plan.record and (plan.bag / 'metadata.yaml').is_file():
            bag = plan.bag
        elif plan.record:
            say(f'the recorder left no bag at {plan.bag}')
            code = code or EXIT_FAILED
        return RunOutcome(
            outcome=outcome, exit_code=code, node=node, signal=sig, codes=codes,
            messages=messages, report=_read_json(plan.report_path),
            loop_report=_read_json(plan.loop_report_path), bag=bag, rig_report=rig_report,
            tails={n: list(p.tail) for n, p in launcher.procs.items()})
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for p in launcher.procs.values():
            p.signal(signal.SIGKILL)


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
