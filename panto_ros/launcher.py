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
``stop_timeout`` after SIGINT gets SIGTERM, then SIGKILL. Exit codes (``conclude``,
which the launch file uses too): 0 finished, 1 a node died or failed or the run timed
out, 2 configuration error (raised as ConfigError before the run), 3 the rig's envelope
tripped (runs with ``rig``: the rig parked, the trip and its cause are in the bag's
rig/status and in rig_report.json), 4 finished but the verdict is degraded (the
watchdog tripped, samples were lost or bridged, overruns above 1 %, a foreign peer; see
panto_ros.analysis.verdict) unless ``allow_degraded``, 5 the recorder could not write
the bag (unwritable folder, full disk or file-size limit; the partial bag stays
readable), 6 the domain already carries a panto_ros run (nothing started), 7 the rig
tripped and the measured state did not confirm its park (the actuator position is
unknown), 130 SIGINT (Ctrl-C), 143 SIGTERM (128 + the signal, the shell convention, so
a supervisor can tell its own stop from a user's Ctrl-C).

One run per domain (``claim_domain``): an exclusive ``flock`` per ROS domain on this
host, held for the run, refuses a second run however close together they start; with
``network`` a DDS probe also looks for panto_ros nodes of other hosts. Every node gets
the plan's ``run_id`` (written into the line geometry, both reports and the bag's
metadata) and watches the graph for foreign publishers on its inputs
(panto_ros.nodes.common.GraphWatch).

With ``rig`` (``panto run --rig virtual``), virtual_rig and rig_bridge take
pantograph_sim's place: the bridge configures and activates itself (tare, ramp in),
runs ``duration`` of closed loop, ramps out, parks and exits; a trip parks and exits 3
(7 when the park is not confirmed). With ``hardware='external'`` (``--hardware
external``) virtual_rig is left out: the rig's own drivers publish the hardware topics,
and the run says which of them have no publisher yet (``HardwareWatch``) while the
bridge waits for them.

``start(plan)`` runs the same in a background thread and returns a RunHandle.
"""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass, field
import enum
import importlib.util
import json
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
#: The catenary's report in the bag folder (its readers' losses, per-sample cost).
LINE_REPORT = 'line_report.json'
#: The nodes' Fast DDS profile in realtime with discovery on this host only (in the
#: config folder): a larger shared-memory segment and port.
REALTIME_PROFILE = 'fastdds/realtime_localhost.xml'
#: The processes in the loop's critical path, at SCHED_FIFO in realtime (a virtual rig's
#: load cell arrived 35 ms late at normal scheduling, even on an idle machine).
LOOP_NODES = ('pantograph_sim', 'catenary', 'virtual_rig', 'rig_bridge')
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
#: Where the rig hardware comes from with ``rig``: virtual_rig, or the rig's own drivers.
HARDWARE = ('virtual', 'external')
#: The hardware topics rig_bridge waits for (and, with an accelerometer, rig/segment/imu).
HARDWARE_TOPICS = ('/rig/load_cell', '/rig/actuator/state')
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
    'pantographs': (int, _limits('catenary', 'pantographs')),
    'spacing': (float, _limits('catenary', 'spacing')),
    'rig': (str, {}),
    'hardware': (str, {'choices': HARDWARE}),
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
    pantographs: int = 1  # on the line, each ``spacing`` m behind the one before
    spacing: float = 200.0
    rig: str | None = None  # rig config (config/rigs): the virtual rig in the loop
    hardware: str = 'virtual'  # with rig: 'external' leaves virtual_rig out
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
    ros_args: list[str] = field(default_factory=list)  # e.g. a namespace, remaps
    node: str = ''  # the node (its parameter table) when ``name`` is an instance's

    def __post_init__(self):
        self.node = self.node or self.name

    def argv(self) -> list[str]:
        """Command line of the process."""
        out = [sys.executable, '-m', self.module, '--ros-args', *self.ros_args]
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
    notes: list[str] = field(default_factory=list)  # what the plan chose, in words
    pantographs: int = 1
    spacing: float = 0.0
    finishers: tuple[str, ...] = (FINISHER,)  # their own exit 0 ends the run
    stop_order: tuple = STOP_ORDER
    run_id: str = ''  # given to every node (parameter run_id), in every report
    network: bool = False  # discovery beyond this host (the domain probe looks there)
    rig_report_path: Path | None = None  # rig_bridge's report (runs with a rig)
    hardware: str = ''  # with a rig: 'virtual' (virtual_rig runs) or 'external'
    hardware_topics: tuple[str, ...] = ()  # what the bridge waits for from the hardware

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
    """Return the step count and simulated duration; refuse a run past the line's end.

    An endless line (``line_length`` infinite) takes any duration but needs one.
    """
    check_value('speed_kmh', cfg.speed_kmh)
    check_value('rate_hz', cfg.rate_hz)
    speed = cfg.speed_kmh / 3.6
    room = line_length - cfg.start_position
    if room <= 0:
        raise ConfigError(f'start_position {cfg.start_position:g} m is not on the line '
                          f'({line_length:g} m long)')
    if math.isinf(room):
        if cfg.duration is None:
            raise ConfigError('the line never ends (its spans repeat): give a duration')
        steps = int(round(cfg.duration * cfg.rate_hz))
    else:
        max_steps = int(math.floor(room / (speed * (1.0 / cfg.rate_hz)) + 1e-9))
        if cfg.duration is None:
            steps = max_steps
        else:
            steps = int(round(cfg.duration * cfg.rate_hz))
            if steps > max_steps:
                raise ConfigError(
                    f'duration {cfg.duration:g} s at {cfg.speed_kmh:g} km/h would run '
                    f'{cfg.duration * speed:.1f} m, past the end of the line ({room:.1f} m '
                    f'from {cfg.start_position:g} m); at most {max_steps / cfg.rate_hz:.3f} s')
    if steps < 1:
        raise ConfigError(f'duration {cfg.duration!r} s is shorter than one step')
    return steps, steps / cfg.rate_hz


def listener_priority(loop_priority: int) -> int:
    """SCHED_FIFO priority of the monitor and the recorder in realtime mode."""
    return max(1, loop_priority // 2)


def line_overrides(cfg: RunConfig, line_length: float) -> tuple[list[str], float, list[str]]:
    """Return the catenary's model overrides for this run, the line length and notes.

    - A run longer than a finite line runs the line's spans repeated without end
      (``line.repeat``), as ``panto simulate --distance`` does.
    - The FE line (model ``fem``) runs as its moving window in realtime mode
      (``window.moving``): a bounded window of spans around the train, the cost that
      fits the 1 kHz tick (issue 10).
    Overrides the run config already gives the catenary (``params.catenary``) win.
    """
    given = cfg.params.get('catenary', {}).get('line_overrides') or []
    given_keys = {e.partition('=')[0].strip() for e in given if e.strip()}
    out, notes = [], []
    speed = cfg.speed_kmh / 3.6
    if (math.isfinite(line_length) and cfg.duration is not None
            and cfg.start_position + cfg.duration * speed > line_length + 1e-9
            and 'line.repeat' not in given_keys):
        out.append('line.repeat=true')
        notes.append(f'{cfg.duration * speed:.0f} m is past the end of the {line_length:g} m '
                     f'line {cfg.catenary!r}: its spans repeated without end (line.repeat)')
        line_length = math.inf
    if cfg.mode == 'realtime' and 'window.moving' not in given_keys:
        try:
            model = (model_config.load_raw('catenaries', cfg.catenary) or {}).get('model')
        except ConfigError:
            model = None
        if model == 'fem':
            out.append('window.moving=true')
            notes.append(f'FE line {cfg.catenary!r} as its moving window (window.moving) '
                         'in realtime mode')
    return out, line_length, notes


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
    given = cfg.params.get('catenary', {}).get('line_overrides') or []
    if line_length is None:
        # The line as the catenary node will load it: with the overrides the run config
        # gives it (line.repeat=true there makes a long duration legitimate).
        line_length = model_config.load_catenary(
            cfg.catenary, node_params.parse_overrides(given) or None).length
    n_p = cfg.pantographs
    if cfg.hardware == 'external' and not cfg.rig:
        raise ConfigError('--hardware external (hardware: external) needs --rig: the rig '
                          "config of the hardware (its limits are the bridge's)")
    if cfg.rig and n_p > 1:
        raise ConfigError(f'--rig puts one pantograph in the loop, not --pantographs {n_p}')
    # start_position is the rearmost pantograph's; the line is told pantograph 1's.
    lead = dataclasses.replace(cfg, start_position=cfg.start_position
                               + (n_p - 1) * cfg.spacing)
    overrides, line_length, notes = line_overrides(lead, line_length)
    steps, duration = steps_for(lead, line_length)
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

    def count(topic: str, others: int, ns: str = '') -> str:
        full = topic if topic.startswith('/') else f'{ns}/{topic}'
        return f'{topic}>={others + (1 if recorded(full) else 0)}'

    # Every listener (each monitor, the recorder) subscribes the latched line geometry
    # only once its readers of the loop's streams have matched their writers on its own
    # side (a writer's matched count comes first, and the reader drops what it is sent
    # until it has matched too: the monitor missed the first 41 samples so). The loop's
    # first sample waits for those subscriptions in the graph.
    listeners = f'/line/geometry>={n_p + (1 if recorded("/line/geometry") else 0)}'

    def sim_wait(ns: str = '', clock: bool = True) -> list[str]:
        out = [count('contact_force', 2, ns)]  # catenary and monitor (+ recorder)
        if recorded(f'{ns}/panhead/state'):
            out.append(count('panhead/state', 0, ns))
        if clock and cfg.mode == 'lockstep' and recorded('/clock'):
            out.append(count('/clock', 0))
        out.append(listeners)
        return out

    if n_p == 1:
        cat_wait = [count('train/odometry', 1), count('wire/excitation', 1)]
    else:
        cat_wait = [count(f'pantograph_{i}/{t}', 1) for i in range(1, n_p + 1)
                    for t in ('train/odometry', 'wire/excitation')]
    # Every monitor (and the recorder) matched to the latched line geometry before t0: a
    # monitor that discovered it late under load finished a realtime run without it
    # (no evaluation window in its final analysis).
    cat_wait.append(count('/line/geometry', n_p))
    run_params = {
        'pantograph_sim': {
            'mode': cfg.mode, 'pantograph': cfg.pantograph, 'rate_hz': cfg.rate_hz,
            'speed_kmh': cfg.speed_kmh, 'substeps': cfg.substeps, 'duration_s': duration,
            'watchdog_s': cfg.watchdog_s,
            'watchdog_action': cfg.watchdog_action, 'wait_for': sim_wait(),
            'start_timeout_s': cfg.start_timeout, 'report_path': str(loop_report),
        },
        'catenary': {
            'mode': cfg.mode, 'catenary': cfg.catenary, 'speed_kmh': cfg.speed_kmh,
            'start_position': lead.start_position, 'rate_hz': cfg.rate_hz,
            'wait_for': cat_wait, 'report_path': str(bag / LINE_REPORT),
        },
        'quality_monitor': {
            'mode': cfg.mode, 'limit_profile': cfg.limit_profile,
            'report_path': str(report), 'print_report': False,
        },
        'recorder': {'bag': str(bag), 'overwrite': bool(cfg.overwrite)},
    }
    streams = ('contact_force', 'panhead/state', 'wire/excitation', 'train/odometry')
    run_params['recorder']['hold_topics'] = ['/line/geometry']
    run_params['recorder']['start_topics'] = [
        t for t in ([f'/{s}' for s in streams] if n_p == 1 else
                    [f'/pantograph_{i}/{s}' for i in range(1, n_p + 1) for s in streams])
        + (['/clock'] if cfg.mode == 'lockstep' else []) if recorded(t)] or ['']
    if n_p > 1:
        run_params['catenary'].update(pantographs=n_p, spacing=cfg.spacing)
    if overrides:
        run_params['catenary']['line_overrides'] = overrides
    run_id = new_run_id()
    for values in run_params.values():
        values['run_id'] = run_id
    if cfg.mode == 'realtime':
        run_params['pantograph_sim']['realtime_priority'] = min(99, cfg.realtime_priority + 1) \
            if cfg.realtime_priority else 0
    start_order, rig_report, hardware_topics = START_ORDER, None, ()
    if cfg.rig:
        from panto_ros.physics.rig.config import load_rig
        rig_report = bag / 'rig_report.json'
        start_order = RIG_START_ORDER
        if cfg.hardware == 'external':
            start_order = tuple(n for n in RIG_START_ORDER if n != 'virtual_rig')
            notes.append('--hardware external: no virtual_rig; rig_bridge waits for the rig '
                         "hardware's topics")
        rig_config = load_rig(cfg.rig)
        hardware_topics = HARDWARE_TOPICS + (
            ('/rig/segment/imu',) if rig_config.accelerometer else ())
        run_params['catenary']['speed_ramp_m'] = rig_config.speed_ramp
        sim = run_params.pop('pantograph_sim')
        run_params['virtual_rig'] = {
            'mode': cfg.mode, 'rig': cfg.rig, 'pantograph': cfg.pantograph,
            'speed_kmh': cfg.speed_kmh, 'rate_hz': cfg.rate_hz, 'substeps': cfg.substeps,
            # The truth no sensor gives (true contact force, segment position, a fault).
            'report_path': str(bag / 'rig_truth.json'), 'run_id': run_id,
        }
        del sim
        bridge_wait = [count('contact_force', 2)]  # catenary and monitor (+ recorder)
        if recorded('/rig/status'):
            bridge_wait.append(count('rig/status', 0))
        bridge_wait.append(listeners)
        run_params['recorder']['start_topics'] = [
            t for t in ('/contact_force', '/wire/excitation', '/train/odometry',
                        '/rig/load_cell', '/rig/actuator/state', '/rig/actuator/command')
            if recorded(t)] or ['']
        run_params['rig_bridge'] = {
            'mode': cfg.mode, 'rig': cfg.rig, 'rate_hz': cfg.rate_hz,
            'catenary': cfg.catenary, 'speed_kmh': cfg.speed_kmh,
            'pantograph': cfg.pantograph,
            'start_position': cfg.start_position, 'duration_s': duration,
            'autostart': True, 'exit_on_trip': True, 'exit_when_parked': True,
            'wait_for': bridge_wait, 'report_path': str(rig_report),
        }
    if cfg.rig and cfg.hardware == 'external':
        del run_params['virtual_rig']  # the rig's own drivers
    for node, extra in cfg.params.items():
        if node not in run_params:
            raise ConfigError(f'params: node {node!r} is not part of this run '
                              f'({", ".join(sorted(run_params))})')
        run_params[node].update(extra)
    if given and overrides:
        # The run's own overrides (for the keys the run config leaves open) and the
        # given ones, both: a given list alone dropped line.repeat, and the line the plan
        # had made endless ended after its configured spans.
        run_params['catenary']['line_overrides'] = list(overrides) + list(given)
    if cfg.rig and 'line_overrides' not in cfg.params.get('rig_bridge', {}):
        # The bridge's shadow line is the catenary node's line.
        run_params['rig_bridge']['line_overrides'] = list(
            run_params['catenary'].get('line_overrides') or [''])
    # The processes: (instance name, node, namespace, parameters).
    instances = []
    for name in start_order:
        if name == 'recorder' and not record:
            continue
        if n_p == 1 or name not in ('pantograph_sim', 'quality_monitor'):
            instances.append((name, name, '', run_params[name]))
            continue
        for i in range(1, n_p + 1):
            ns = f'/pantograph_{i}'
            own = dict(run_params[name])
            if name == 'pantograph_sim':
                own.update(wait_for=sim_wait(ns, clock=i == 1),
                           report_path=str(bag / f'loop_report_{i}.json'),
                           publish_clock=i == 1)
            else:
                own.update(report_path=str(bag / f'quality_report_{i}.json'))
            instances.append((f'{name}_{i}', name, ns, own))
    shipped = {n: params_dir / f'{n}.yaml' for n in NODE_MODULES}
    errors = []
    merged_params = {}
    for inst, node, _ns, values in instances:
        merged = _shipped_parameters(shipped[node], node) if shipped[node].is_file() else {}
        merged_params[inst] = {**merged, **values}
        errors += [f'{inst}: {e}' if inst != node else e
                   for e in check_node_parameters(node, merged_params[inst])]
    if errors:
        raise ConfigError('node parameters refused before start:\n  ' + '\n  '.join(errors))
    disc_env, discovery = discovery_env(cfg.network)
    workdir.mkdir(parents=True, exist_ok=True)
    nodes = []
    for inst, node, ns, values in instances:
        generated = workdir / f'{inst}.yaml'
        if ns:
            # A namespaced node matches its parameter file by its full name: the shipped
            # file's plain key would not reach it, so its values are merged in here.
            files, key, dump = [], f'{ns}/{node}', merged_params[inst]
        else:
            files = [shipped[node]] if shipped[node].is_file() else []
            key, dump = node, values
        with open(generated, 'w', encoding='utf-8') as f:
            yaml.safe_dump({key: {'ros__parameters': dump}}, f, default_flow_style=False,
                           sort_keys=True)
        files.append(generated)
        env = dict(disc_env)
        if cfg.mode == 'realtime' and node in LOOP_NODES and cfg.realtime_priority > 0:
            # The whole process (DDS receive threads, executor) at SCHED_FIFO; the tick
            # thread one above (pantograph_sim's realtime_priority parameter).
            env['PANTO_RT_PRIORITY'] = str(cfg.realtime_priority)
        elif cfg.mode == 'realtime' and cfg.realtime_priority > 1:
            # The listeners (monitor, recorder) below the loop but above every normal
            # process: their best-effort readers drop what they cannot take in time,
            # and on a loaded machine they lost up to 8 % of the samples at normal
            # scheduling, none at SCHED_FIFO (bench_soak.py, load average 14-20).
            env['PANTO_RT_PRIORITY'] = str(listener_priority(cfg.realtime_priority))
        if cfg.mode == 'realtime' and not cfg.network and \
                'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ:
            # Shared memory with room for a stalled listener (the file says why).
            env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(model_config.config_dir()
                                                        / REALTIME_PROFILE)
        ros_args = []
        if ns:
            ros_args = ['-r', f'__ns:={ns}']
            if node == 'quality_monitor':  # one line for all: its geometry is global
                ros_args += ['-r', 'line/geometry:=/line/geometry']
        nodes.append(NodeSpec(inst, NODE_MODULES[node], files, values, env, ros_args, node))
    sims = tuple(i[0] for i in instances if i[1] == 'pantograph_sim')
    monitors = tuple(i[0] for i in instances if i[1] == 'quality_monitor')
    stop_order = (sims, 'catenary', (*monitors, 'recorder'))
    if n_p > 1:
        notes.append(f'{n_p} pantographs {cfg.spacing:g} m apart, pantograph 1 leading at '
                     f'{lead.start_position:g} m: pantograph_i/... topics, one '
                     'pantograph_sim and quality_monitor each')
    return RunPlan(nodes=nodes, bag=bag, steps=steps, duration=duration, mode=cfg.mode,
                   line_length=line_length, report_path=report, loop_report_path=loop_report,
                   record=record, start_timeout=cfg.start_timeout, discovery=discovery,
                   notes=notes, pantographs=n_p, spacing=cfg.spacing if n_p > 1 else 0.0,
                   finishers=(RIG_FINISHER,) if cfg.rig else sims,
                   stop_order=RIG_STOP_ORDER if cfg.rig else stop_order,
                   run_id=run_id, network=bool(cfg.network), rig_report_path=rig_report,
                   hardware=cfg.hardware if cfg.rig else '', hardware_topics=hardware_topics)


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
    'pantographs': 'pantographs on the line (namespaced pantograph_i/)',
    'spacing': 'metres between consecutive pantographs',
    'rig': 'rig config (config/rigs): virtual_rig and rig_bridge replace pantograph_sim',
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
    #: A run with a rig: the envelope tripped or the e-stop was pressed, and rig_bridge
    #: exited EXIT_TRIPPED (the rig parked; ``panto run`` exits 3) or EXIT_NOT_PARKED (the
    #: park was not confirmed; ``panto run`` exits 7).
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


def combine_reports(plan: RunPlan) -> None:
    """Write the run's reports of several pantographs: pantograph 1's, with a list of all.

    quality_report.json and loop_report.json hold pantograph 1's (the leading one's)
    figures at the top, as a one-pantograph run does, and ``pantographs``: one report
    per pantograph (``index`` from 1, ``offset_m`` along the track from pantograph 1).
    """
    from panto_ros.nodes.common import write_json
    for target, stem in ((plan.report_path, 'quality_report'),
                         (plan.loop_report_path, 'loop_report')):
        parts = [_read_json(plan.bag / f'{stem}_{i}.json')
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


def _read_json(path: Path):
    import json
    try:
        with open(path, encoding='utf-8') as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def new_run_id() -> str:
    """Return a fresh run id: UTC time and 8 random hex digits."""
    import uuid
    return time.strftime('%Y%m%dT%H%M%SZ', time.gmtime()) + '-' + uuid.uuid4().hex[:8]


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


def _run_losses(plan: RunPlan, loop: dict | None) -> tuple[dict, dict | None, list[str]]:
    """Return every node's reader counts per stream, the bag's completeness and reasons.

    The counts are the readers' own (``nodes.common.ReaderLoss``): the monitors' in
    their reports, pantograph_sim's in the loop report (its wire misses counted against
    what the catenary sent), the catenary's in line_report.json, the recorder's in
    metadata.yaml (``reader_losses``). The bag is complete when the recorder holds every
    sample that was sent: every step is one contact_force and one panhead/state sample,
    plus t0 and each re-send (``retransmits``); the recorder's sequence numbers count
    the other streams' gaps. With several pantographs each has its topics
    (``/pantograph_i/contact_force``) and its loop figures (the loop report's
    ``pantographs`` list).
    """
    from panto_ros.analysis import losses
    line = _read_json(plan.bag / LINE_REPORT)
    nodes: dict[str, dict] = {}
    if plan.pantographs > 1:
        loops = [(f'/pantograph_{i}', lp or {}) for i, lp in
                 enumerate((loop or {}).get('pantographs') or [], start=1)]
    else:
        loops = [('', loop or {})]
    for i, (ns, lp) in enumerate(loops, start=1):
        suffix = f'_{i}' if ns else ''
        monitor = _read_json(plan.bag / f'quality_report{suffix}.json') or {}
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
    bag = losses.bag_status({t: e for t, e in readers.items() if any(
        t.endswith(s) for s in losses.LOOP_TOPICS)}, counts, sent)
    return nodes, bag, losses.recorder_reasons(bag)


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


@dataclass
class Ending:
    """How a run ends (``conclude``): panto run's exit code and the reports it read."""

    code: int
    report: dict | None = None
    loop_report: dict | None = None
    rig_report: dict | None = None
    bag: Path | None = None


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
    rig_report = _read_json(plan.rig_report_path) if plan.rig_report_path else None
    if outcome is Outcome.TRIPPED:
        trip = ((rig_report or {}).get('trips') or [{}])[0]
        what = f'{trip.get("code", "?")}: {trip.get("reason", "see the rig report")}'
        if RIG_EXITS.get(status) == EXIT_NOT_PARKED and not (rig_report or {}).get('trips'):
            say('the run ended but the rig did NOT confirm its park: actuator position '
                "unknown (see rig_bridge's log)")
        elif RIG_EXITS.get(status) == EXIT_NOT_PARKED:
            say(f'the rig tripped and NOT parked: actuator position unknown ({what})')
        else:
            say(f'the rig tripped ({what}); the rig parked')
        code = RIG_EXITS.get(status, EXIT_TRIPPED)
    elif outcome is Outcome.DIED and node == 'recorder' and status == EXIT_WRITE_FAILED:
        say(f'the recorder could not write the bag {plan.bag} (see its error); stopped '
            'the others')
        code = EXIT_WRITE_FAILED
    elif outcome is Outcome.DIED:
        say(f'node {node!r} died ({describe_exit(status)}); stopped the others')
        code = EXIT_FAILED
    elif outcome is Outcome.TIMEOUT:
        say(f'the run did not finish within {timeout:g} s wall time; stopped the nodes'
            + (f'; the rig hardware never published {", ".join(missing)}' if missing
               else ''))
        code = EXIT_FAILED
    elif outcome is Outcome.INTERRUPTED:
        name = signal.Signals(sig).name if sig else 'stop requested'
        say(f'interrupted ({name}); nodes stopped')
        code = 128 + sig if sig else EXIT_SIGINT
    else:
        code = EXIT_OK
    for n, c in codes.items():
        if n == 'recorder' and c == EXIT_WRITE_FAILED and n != node:
            say(f'the recorder could not write all of the bag {plan.bag} (see its error)')
            code = code or EXIT_WRITE_FAILED
        elif c not in (0, None) and n != node:
            say(f'node {n!r} failed on stop ({describe_exit(c)})')
            code = code or EXIT_FAILED
    bag = None
    if plan.record and (plan.bag / 'metadata.yaml').is_file():
        bag = plan.bag
    elif plan.record:
        say(f'the recorder left no bag at {plan.bag}')
        code = code or EXIT_FAILED
    if plan.pantographs > 1:
        combine_reports(plan)
    loop = _read_json(plan.loop_report_path)
    report, degraded = _judge(plan, _read_json(plan.report_path), loop, say, rig_report)
    if degraded and code == EXIT_OK:
        if allow_degraded:
            say('the verdict is degraded (allowed by --allow-degraded)')
        else:
            say(f'the verdict is degraded, exit {EXIT_DEGRADED} (--allow-degraded to '
                'accept it): ' + '; '.join(report.get('reasons') or []))
            code = EXIT_DEGRADED
    return Ending(code, report, loop, rig_report, bag)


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


def run(plan: RunPlan, *, timeout: float | None = None,
        echo: Callable[[str], None] | None = print,
        log: Callable[[str], None] | None = _stderr,
        stop: threading.Event | None = None, handle_signals: bool = True,
        on_start: Callable[[Launcher], None] | None = None, stop_timeout: float = 15.0,
        env: dict | None = None, allow_degraded: bool = False) -> RunOutcome:
    """Start the plan's nodes, wait for the end of the run, stop them in order.

    First the domain is claimed (``claim_domain``): DomainBusy is raised, and nothing
    started, when another panto_ros run holds it.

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
    allow_degraded
        A finished run whose verdict is degraded exits 0, not ``EXIT_DEGRADED``.

    Returns
    -------
    RunOutcome
        How the run ended, the exit code, the reports and the bag.
    """
    timeout = plan.default_timeout() if timeout is None else timeout
    lock = claim_domain(plan, env)
    interrupted = stop if stop is not None else threading.Event()
    received: list[int] = []
    launcher = Launcher(plan.nodes, env=env, echo=echo, stop_timeout=stop_timeout)
    previous = {}

    def on_signal(signum, frame):
        received.append(signum)
        # Not interrupted.set() here: the handler runs in the main thread between two
        # bytecodes, possibly inside interrupted.wait() holding the Event's lock, and
        # set() takes that (non-reentrant) lock: the run deadlocked
        # (test_run_outcome_interrupted hung once). A thread sets it once the lock is free.
        threading.Thread(target=interrupted.set, daemon=True).start()

    if handle_signals and threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    messages: list[str] = []

    def say(text: str) -> None:
        messages.append(text)
        tell(text)

    def tell(text: str) -> None:
        if log is not None:
            log(f'panto run: {text}')
    watch = None
    try:
        launcher.start()
        if plan.hardware == 'external':
            watch = HardwareWatch(plan, tell, env)
        if on_start is not None:
            on_start(launcher)
        names = {s.name for s in plan.nodes}
        finishers = [f for f in plan.finishers if f in names] or None
        outcome, node, status = launcher.wait(finishers, timeout=timeout,
                                              interrupted=interrupted)
        if outcome is Outcome.DIED and node == RIG_FINISHER and status in RIG_EXITS:
            outcome = Outcome.TRIPPED
        if outcome in (Outcome.FINISHED, Outcome.TRIPPED):
            codes = launcher.stop(order=plan.stop_order[1:])
        else:
            codes = launcher.stop(order=plan.stop_order)
        sig = received[0] if received else None
        missing = watch.close() if watch is not None else []
        end = conclude(plan, outcome, node, status, codes, say, sig=sig, timeout=timeout,
                       allow_degraded=allow_degraded, missing=missing)
        return RunOutcome(
            outcome=outcome, exit_code=end.code, node=node, signal=sig, codes=codes,
            messages=messages, report=end.report, loop_report=end.loop_report, bag=end.bag,
            rig_report=end.rig_report,
            tails={n: list(p.tail) for n, p in launcher.procs.items()})
    finally:
        if watch is not None:
            watch.close()
        lock.release()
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
