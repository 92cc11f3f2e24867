"""The plan of a run: which node processes, with which parameters, in which order.

``plan_run`` turns a RunConfig into NodeSpecs (per node: the shipped parameter file
config/params/<node>.yaml, then a generated one with the run's values) and a RunPlan.
One function per concern: the line and its overrides, the loop's parameters, the start
conditions (``_Waits``), the rig, the namespaces of N pantographs, the check of every
node's merged parameters. Every configuration error is raised before anything starts.
``launch/panto_ros.launch.py`` starts this same plan (``plan_from_launch_arguments``).
See docs/run_engine.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import importlib.util
import math
import os
from pathlib import Path
import sys
import time
from typing import Callable, Mapping, NamedTuple

import yaml

from panto_ros import config as model_config
from panto_ros.nodes import params as node_params
from panto_ros.physics.params import ConfigError
from panto_ros.run.config import (
    NODE_MODULES,
    RunConfig,
    check_run_config,
    check_value,
    config_from_launch_arguments,
)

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
#: The catenary's report in the bag folder (its readers' losses, per-sample cost).
LINE_REPORT = 'line_report.json'
#: The nodes' Fast DDS profile in realtime with discovery on this host only (in the
#: config folder): a larger shared-memory segment and port (docs/qos_transports.md).
REALTIME_PROFILE = 'fastdds/realtime_localhost.xml'
#: The processes in the loop's critical path, at SCHED_FIFO in realtime (a virtual rig's
#: load cell arrived 35 ms late at normal scheduling, even on an idle machine).
LOOP_NODES = ('pantograph_sim', 'catenary', 'virtual_rig', 'rig_bridge')
#: The hardware topics rig_bridge waits for (and, with an accelerometer, rig/segment/imu).
HARDWARE_TOPICS = ('/rig/load_cell', '/rig/actuator/state')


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
      fits the 1 kHz tick (issue 10); a line with overlaps (``line.overlap``) not: it
      steps the one or two tension sections under the panhead.
    - A line with a geometry deviation (``deviation``) is the finite FE line as built,
      stepped whole in realtime too. Past its end, lockstep repeats its spans as built
      (the moving window takes the track's deviation); realtime refuses it, since each
      window is built at the shift into it (18-238 ms, the tick overruns).
    Overrides the run config already gives the catenary (``params.catenary``) win.
    """
    given = cfg.params.get('catenary', {}).get('line_overrides') or []
    given_keys = {e.partition('=')[0].strip() for e in given if e.strip()}
    out, notes = [], []
    speed = cfg.speed_kmh / 3.6
    past_end = (math.isfinite(line_length) and cfg.duration is not None
                and cfg.start_position + cfg.duration * speed > line_length + 1e-9)
    if cfg.deviation is not None:
        seed = 'of the file' if cfg.seed is None else cfg.seed
        if past_end and cfg.mode == 'realtime':
            room = line_length - cfg.start_position
            most = math.floor(room / (speed / cfg.rate_hz) + 1e-9) / cfg.rate_hz
            raise ConfigError(
                f'duration {cfg.duration:g} s at {cfg.speed_kmh:g} km/h would run '
                f'{cfg.duration * speed:.1f} m, past the end of the {line_length:g} m line '
                f'{cfg.catenary!r} ({room:.1f} m from {cfg.start_position:g} m): with the '
                f'geometry deviation {cfg.deviation!r} it is the finite FE line as built, '
                'whose spans are not repeated in realtime mode (repeated, its moving window '
                'builds each window at the shift into it, 18-238 ms, and the tick overruns: '
                f'docs/lines.md); at most {max(most, 0.0):.3f} s, or --mode lockstep')
        if past_end and 'line.repeat' not in given_keys:
            out.append('line.repeat=true')
            notes.append(f'line {cfg.catenary!r} as built (deviation {cfg.deviation!r}, seed '
                         f'{seed}): {cfg.duration * speed:.0f} m is past the end of its '
                         f'{line_length:g} m, so its spans repeated without end (line.repeat), '
                         'each window of the moving window taking the deviation of the '
                         'track it holds')
            return out, math.inf, notes
        notes.append(f'line {cfg.catenary!r} as built (deviation {cfg.deviation!r}, seed '
                     f'{seed}): the finite FE line, stepped whole'
                     + (' in realtime mode (no moving window)' if cfg.mode == 'realtime'
                        else ''))
        return out, line_length, notes
    if past_end and 'line.repeat' not in given_keys:
        out.append('line.repeat=true')
        notes.append(f'{cfg.duration * speed:.0f} m is past the end of the {line_length:g} m '
                     f'line {cfg.catenary!r}: its spans repeated without end (line.repeat)')
        line_length = math.inf
    if cfg.mode == 'realtime' and 'window.moving' not in given_keys:
        try:
            raw = model_config.load_raw('catenaries', cfg.catenary) or {}
        except ConfigError:
            raw = {}
        line = ((raw.get('parameters') or {}).get('line') or {})
        # A line with overlaps models each tension section whole (no moving window).
        overlaps = isinstance(line, dict) and 'overlap' in line
        if raw.get('model') == 'fem' and not overlaps:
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


#: The kernel's realtime throttling: SCHED_FIFO tasks get this much of each period.
RT_RUNTIME_FILE = Path('/proc/sys/kernel/sched_rt_runtime_us')
RT_PERIOD_FILE = Path('/proc/sys/kernel/sched_rt_period_us')


def rt_throttling(runtime_file: Path = RT_RUNTIME_FILE,
                  period_file: Path = RT_PERIOD_FILE) -> tuple[int, int] | None:
    """Return the kernel's RT throttling (runtime, period) in us; None when off or unknown."""
    try:
        runtime = int(runtime_file.read_text().split()[0])
        period = int(period_file.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return None if runtime < 0 or runtime >= period else (runtime, period)


def rt_throttling_note(throttle: tuple[int, int] | None) -> str | None:
    """Say what RT throttling does to a realtime rig loop, or None when it is off.

    Measured here (2 cores, a quiet machine by cyclictest): the rig loop's SCHED_FIFO
    processes (bridge, virtual rig, catenary, monitor, recorder) use 1.05 cores on
    average over a run, more at times; with the default 950000 of 1000000 us the
    kernel stopped them for up to 50 ms at a time and 7 of 7 runs of 25 s tripped
    stale (20 ms) 2-18 s into the loop; with throttling off, 5 of 5 ran the 25 s with
    no trip (4 degraded by recorder losses).
    """
    if throttle is None:
        return None
    runtime, period = throttle
    return (f'kernel RT throttling is on (sched_rt_runtime_us {runtime} of '
            f'sched_rt_period_us {period}): SCHED_FIFO processes that use more than '
            f'{runtime / period:.0%} of a CPU are stopped for the rest of each '
            f'{period / 1e6:g} s period (up to {(period - runtime) / 1e3:g} ms), beyond the '
            "rig's stale limit; the rig loop comes close on 2 cores. On a rig PC: sysctl "
            'kernel.sched_rt_runtime_us=-1 (README, "The rig PC")')


def _shipped_parameters(path: Path, node: str) -> dict:
    """Return the ros__parameters of ``node`` in a shipped parameter file."""
    data = model_config.read_yaml(path) or {}
    section = data.get(node) or data.get('/**') or {}
    return dict(section.get('ros__parameters') or {})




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



def new_run_id() -> str:
    """Return a fresh run id: UTC time and 8 random hex digits."""
    import uuid
    return time.strftime('%Y%m%dT%H%M%SZ', time.gmtime()) + '-' + uuid.uuid4().hex[:8]



class _Instance(NamedTuple):
    """One process of the plan: instance name, node (its table), namespace, parameters."""

    name: str
    node: str
    ns: str
    values: dict


@dataclass
class _Waits:
    """The start conditions: the ``topic>=n`` matched subscriptions each node waits for.

    So that no sample is lost: pantograph_sim (or rig_bridge) waits until its first
    sample has every listener, the catenary holds its t0 answer likewise, and the
    recorder is counted wherever it records the topic.
    """

    pantographs: int
    mode: str
    recorded: Callable[[str], bool]

    def count(self, topic: str, others: int, ns: str = '') -> str:
        """Return ``topic>=n``: ``others`` subscribers, and the recorder if it records it."""
        full = topic if topic.startswith('/') else f'{ns}/{topic}'
        return f'{topic}>={others + (1 if self.recorded(full) else 0)}'

    def listeners(self) -> str:
        """Return the wait for every listener (each monitor, the recorder) on the geometry."""
        # A listener subscribes the geometry only once its readers of the loop's streams
        # have matched their writers on its own side (a writer's matched count comes
        # first, and the reader drops what it is sent until it has matched too: the
        # monitor missed the first 41 samples so). The first sample waits for those.
        return self.count('/line/geometry', self.pantographs)

    def sim(self, ns: str = '', clock: bool = True) -> list[str]:
        """Return pantograph_sim's (in namespace ``ns``); ``clock``: it publishes /clock."""
        out = [self.count('contact_force', 2, ns)]  # catenary and monitor (+ recorder)
        if self.recorded(f'{ns}/panhead/state'):
            out.append(self.count('panhead/state', 0, ns))
        if clock and self.mode == 'lockstep' and self.recorded('/clock'):
            out.append(self.count('/clock', 0))
        out.append(self.listeners())
        return out

    def catenary(self) -> list[str]:
        """Return the catenary's, before its t0 answer."""
        n_p = self.pantographs
        if n_p == 1:
            out = [self.count('train/odometry', 1), self.count('wire/excitation', 1)]
        else:
            out = [self.count(f'pantograph_{i}/{t}', 1) for i in range(1, n_p + 1)
                   for t in ('train/odometry', 'wire/excitation')]
        # Every monitor (and the recorder) matched to the latched line geometry before t0:
        # a monitor that discovered it late under load finished a realtime run without it
        # (no evaluation window in its final analysis).
        out.append(self.listeners())
        return out

    def bridge(self) -> list[str]:
        """Return rig_bridge's, in pantograph_sim's place."""
        out = [self.count('contact_force', 2)]  # catenary and monitor (+ recorder)
        if self.recorded('/rig/status'):
            out.append(self.count('rig/status', 0))
        out.append(self.listeners())
        return out

    def recorder_start(self, rig: bool) -> list[str]:
        """Return the streams whose first samples start the recorder's bag (['']: none)."""
        if rig:
            topics = ['/contact_force', '/wire/excitation', '/train/odometry',
                      '/rig/load_cell', '/rig/actuator/state', '/rig/actuator/command']
        else:
            streams = ('contact_force', 'panhead/state', 'wire/excitation', 'train/odometry')
            topics = [f'/{s}' for s in streams] if self.pantographs == 1 else [
                f'/pantograph_{i}/{s}' for i in range(1, self.pantographs + 1)
                for s in streams]
            topics += ['/clock'] if self.mode == 'lockstep' else []
        return [t for t in topics if self.recorded(t)] or ['']


def plan_run(cfg: RunConfig, workdir: Path, *, line_length: float | None = None,
             params_dir: Path | None = None) -> RunPlan:
    """Turn a run config into node processes; writes the generated parameter files.

    Every configuration error (a field out of range, a broken model file, a node
    parameter its table refuses, an existing bag) raises ConfigError here, before any
    node starts and before anything but ``workdir`` is written. ``line_length`` (m)
    skips loading the catenary model (tests); the pantograph model is always loaded.
    """
    check_run_config(cfg)
    lead, line, line_length, overrides, notes = _plan_line(cfg, line_length)
    steps, duration = steps_for(lead, line_length)
    bag = _plan_bag(cfg)
    params_dir = model_config.config_dir() / 'params' if params_dir is None else params_dir
    recorded = recorded_topics(cfg.params.get('recorder', {})) if cfg.record else \
        (lambda t: False)
    waits = _Waits(cfg.pantographs, cfg.mode, recorded)
    run_id = new_run_id()
    run_params = _loop_parameters(cfg, lead, duration, bag, waits, overrides, run_id)
    start_order, hardware_topics = START_ORDER, ()
    if cfg.rig:
        start_order, hardware_topics = _plan_rig(cfg, run_params, duration, bag, waits,
                                                 notes)
    _apply_given(cfg, run_params, overrides)
    instances = _instances(cfg, start_order, run_params, waits, bag)
    shipped = {n: params_dir / f'{n}.yaml' for n in NODE_MODULES}
    merged = _checked_parameters(instances, shipped)
    _check_overlap_contact(merged, line)
    if cfg.rig:
        _check_shadow_line(cfg, merged['rig_bridge'])
    disc_env, discovery = discovery_env(cfg.network)
    workdir.mkdir(parents=True, exist_ok=True)
    nodes = [_node_spec(cfg, inst, merged[inst.name], shipped[inst.node], workdir, disc_env)
             for inst in instances]
    sims = tuple(i.name for i in instances if i.node == 'pantograph_sim')
    monitors = tuple(i.name for i in instances if i.node == 'quality_monitor')
    n_p = cfg.pantographs
    if n_p > 1:
        notes.append(f'{n_p} pantographs {cfg.spacing:g} m apart, pantograph 1 leading at '
                     f'{lead.start_position:g} m: pantograph_i/... topics, one '
                     'pantograph_sim and quality_monitor each')
    return RunPlan(nodes=nodes, bag=bag, steps=steps, duration=duration, mode=cfg.mode,
                   line_length=line_length, report_path=bag / 'quality_report.json',
                   loop_report_path=bag / 'loop_report.json', record=cfg.record,
                   start_timeout=cfg.start_timeout, discovery=discovery, notes=notes,
                   pantographs=n_p, spacing=cfg.spacing if n_p > 1 else 0.0,
                   finishers=(RIG_FINISHER,) if cfg.rig else sims,
                   stop_order=RIG_STOP_ORDER if cfg.rig else (sims, 'catenary',
                                                              (*monitors, 'recorder')),
                   run_id=run_id, network=bool(cfg.network),
                   rig_report_path=bag / 'rig_report.json' if cfg.rig else None,
                   hardware=cfg.hardware if cfg.rig else '', hardware_topics=hardware_topics)


def _plan_line(cfg: RunConfig, line_length: float | None
               ) -> tuple[RunConfig, object, float, list[str], list[str]]:
    """Load the models; return the leading pantograph's config, the line, its overrides.

    Also refuses the combinations no plan can run (external hardware without a rig, a
    rig with several pantographs). Returns (lead, the line as loaded or None when
    ``line_length`` was given, its length, the catenary's overrides, notes).
    """
    model_config.load_pantograph(cfg.pantograph)
    n_p = cfg.pantographs
    line = None
    deviation = _check_deviation(cfg)
    if line_length is None:
        # The line as the catenary node will load it: with the overrides the run config
        # gives it (line.repeat=true there makes a long duration legitimate) and the
        # deviation (the lines that take none refuse it by name).
        given = cfg.params.get('catenary', {}).get('line_overrides') or []
        line = model_config.load_catenary(cfg.catenary,
                                          node_params.parse_overrides(given) or None,
                                          **deviation)
        line_length = line.length
        if getattr(line, 'wire_slots', 1) > 1 and (cfg.rig or n_p > 1):
            raise ConfigError(f'{cfg.catenary}: a line with overlaps (two contact wires under '
                              'the panhead) runs with one simulated pantograph: '
                              + ('a rig presents one wire to its pantograph' if cfg.rig
                                 else f'not --pantographs {n_p}'))
    if cfg.hardware == 'external' and not cfg.rig:
        raise ConfigError('--hardware external (hardware: external) needs --rig: the rig '
                          "config of the hardware (its limits are the bridge's)")
    if cfg.rig and n_p > 1:
        raise ConfigError(f'--rig puts one pantograph in the loop, not --pantographs {n_p}')
    # start_position is the rearmost pantograph's; the line is told pantograph 1's.
    lead = dataclasses.replace(cfg, start_position=cfg.start_position
                               + (n_p - 1) * cfg.spacing)
    overrides, line_length, notes = line_overrides(lead, line_length)
    return lead, line, line_length, overrides, notes


def _check_deviation(cfg: RunConfig) -> dict:
    """Return ``load_catenary``'s deviation arguments; refuse what no deviated run can take.

    A seed without a deviation, a deviation file that does not load (named), and a
    deviation or seed given as a node parameter (``params``): the run's own keys are
    the ones the plan checks the line with and gives both nodes that load it.
    """
    for node in ('catenary', 'rig_bridge'):
        given = sorted(set(cfg.params.get(node, {})) & {'deviation', 'seed'})
        if given:
            raise ConfigError(f'params: {node}: {", ".join(given)}: the geometry deviation '
                              "is the run's own (deviation:, seed: or --deviation, --seed), "
                              'which the plan checks the line with and gives every node '
                              'that loads it')
    if cfg.deviation is None:
        if cfg.seed is not None:
            raise ConfigError(f'--seed {cfg.seed} (seed: {cfg.seed}) draws a geometry '
                              'deviation: give --deviation FILE (deviation: FILE) too')
        return {}
    try:
        model_config.load_deviation(cfg.deviation, cfg.seed)
    except ConfigError as exc:
        raise ConfigError(f'--deviation {cfg.deviation} (deviation: {cfg.deviation}): '
                          f'{exc}') from None
    return {'deviation': cfg.deviation, 'seed': cfg.seed}


def _check_overlap_contact(merged: dict, line) -> None:
    """Refuse a contact law other than the line's on a line with overlaps.

    The catenary recovers each wire's share of the contact force from the sum
    (physics.catenary.overlap.split_force): exact for the line's penalty law only.
    """
    ps = merged.get('pantograph_sim')
    if ps is None or line is None or getattr(line, 'wire_slots', 1) <= 1:
        return
    k = line.contact_stiffness
    if float(ps.get('contact_damping', 0.0)) != 0.0 or float(
            ps.get('contact_stiffness', k)) != k:
        raise ConfigError('node parameters refused before start:\n  pantograph_sim: a line '
                          f'with overlaps needs contact_damping 0 and contact_stiffness {k:g} '
                          f"N/m (the line's), got {ps.get('contact_damping')} and "
                          f"{ps.get('contact_stiffness')}")


def _plan_bag(cfg: RunConfig) -> Path:
    """Return the bag folder (absolute); refuse an existing one or a missing recorder."""
    bag = Path(cfg.bag) if cfg.bag else Path(time.strftime('panto_run_%Y_%m_%d-%H_%M_%S',
                                                           time.gmtime()))
    bag = bag.absolute()
    if cfg.record and bag.exists() and not cfg.overwrite:
        raise ConfigError(f'{bag} exists; choose another --bag or pass --overwrite')
    if cfg.record and importlib.util.find_spec(NODE_MODULES['recorder']) is None:
        raise ConfigError('the recorder node (panto_ros.nodes.recorder) is not installed; '
                          'run with --no-record')
    return bag


def _loop_parameters(cfg: RunConfig, lead: RunConfig, duration: float, bag: Path,
                     waits: _Waits, overrides: list[str], run_id: str) -> dict[str, dict]:
    """Return the run's own parameters of the simulated loop's four nodes."""
    run_params = {
        'pantograph_sim': {
            'mode': cfg.mode, 'pantograph': cfg.pantograph, 'rate_hz': cfg.rate_hz,
            'speed_kmh': cfg.speed_kmh, 'substeps': cfg.substeps, 'duration_s': duration,
            'watchdog_s': cfg.watchdog_s,
            'watchdog_action': cfg.watchdog_action, 'wait_for': waits.sim(),
            'start_timeout_s': cfg.start_timeout, 'report_path': str(bag / 'loop_report.json'),
        },
        'catenary': {
            'mode': cfg.mode, 'catenary': cfg.catenary, 'speed_kmh': cfg.speed_kmh,
            'start_position': lead.start_position, 'rate_hz': cfg.rate_hz,
            'wait_for': waits.catenary(), 'report_path': str(bag / LINE_REPORT),
        },
        'quality_monitor': {
            'mode': cfg.mode, 'limit_profile': cfg.limit_profile,
            'report_path': str(bag / 'quality_report.json'), 'print_report': False,
        },
        'recorder': {'bag': str(bag), 'overwrite': bool(cfg.overwrite),
                     'start_topics': waits.recorder_start(rig=False),
                     # Only the geometry, whose subscriptions the loop's start counts,
                     # waits for the start topics: other latched topics go in at once.
                     'hold_topics': ['/line/geometry']},
    }
    if cfg.pantographs > 1:
        run_params['catenary'].update(pantographs=cfg.pantographs, spacing=cfg.spacing)
    if overrides:
        run_params['catenary']['line_overrides'] = overrides
    if cfg.deviation is not None:
        run_params['catenary'].update(deviation=cfg.deviation,
                                      seed=-1 if cfg.seed is None else cfg.seed)
    for values in run_params.values():
        values['run_id'] = run_id
    if cfg.mode == 'realtime':
        run_params['pantograph_sim']['realtime_priority'] = min(99, cfg.realtime_priority + 1) \
            if cfg.realtime_priority else 0
    return run_params


def _plan_rig(cfg: RunConfig, run_params: dict[str, dict], duration: float, bag: Path,
              waits: _Waits, notes: list[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Put virtual_rig and rig_bridge in pantograph_sim's place (``run_params``, in place).

    With ``hardware`` external virtual_rig is left out: the rig's own drivers. Returns
    the start order and the hardware topics the bridge waits for.
    """
    from panto_ros.config import load_rig
    start_order = RIG_START_ORDER
    if cfg.mode == 'realtime' and cfg.realtime_priority > 0:
        note = rt_throttling_note(rt_throttling())
        if note is not None:
            notes.append(note)
    if cfg.hardware == 'external':
        start_order = tuple(n for n in RIG_START_ORDER if n != 'virtual_rig')
        notes.append('--hardware external: no virtual_rig; rig_bridge waits for the rig '
                     "hardware's topics")
    _check_rig_deviation(cfg)
    rig_config = load_rig(cfg.rig)
    hardware_topics = HARDWARE_TOPICS + (
        ('/rig/segment/imu',) if rig_config.accelerometer else ())
    run_params['catenary']['speed_ramp_m'] = rig_config.speed_ramp
    run_id = run_params.pop('pantograph_sim')['run_id']
    if cfg.hardware != 'external':  # else the rig's own drivers
        run_params['virtual_rig'] = {
            'mode': cfg.mode, 'rig': cfg.rig, 'pantograph': cfg.pantograph,
            'speed_kmh': cfg.speed_kmh, 'rate_hz': cfg.rate_hz, 'substeps': cfg.substeps,
            # The truth no sensor gives (true contact force, segment position, a fault).
            'report_path': str(bag / 'rig_truth.json'), 'run_id': run_id,
        }
        if cfg.mode == 'realtime' and cfg.realtime_priority:
            # Its tick thread one above the loop's processes, as pantograph_sim's: the rig
            # it stands in for keeps its own time. At the same SCHED_FIFO priority it
            # waited while rig_bridge's configure and the catenary's start-up computed on
            # both cores: it woke 31-175 ms late, and clean runs degraded on its silence.
            run_params['virtual_rig']['realtime_priority'] = min(99, cfg.realtime_priority + 1)
    run_params['recorder']['start_topics'] = waits.recorder_start(rig=True)
    run_params['rig_bridge'] = {
        'mode': cfg.mode, 'rig': cfg.rig, 'rate_hz': cfg.rate_hz,
        'catenary': cfg.catenary, 'speed_kmh': cfg.speed_kmh,
        'pantograph': cfg.pantograph,
        'start_position': cfg.start_position, 'duration_s': duration,
        'autostart': True, 'exit_on_trip': True, 'exit_when_parked': True,
        'wait_for': waits.bridge(), 'report_path': str(bag / 'rig_report.json'),
    }
    return start_order, hardware_topics


def _check_shadow_line(cfg: RunConfig, bridge: dict) -> None:
    """Refuse a rig run whose predictor steps a shadow line it cannot restore (the FE line).

    The model's class is enough (compensation.check_shadow_line): every FE line
    (``fem``: the finite line, its moving window, the overlaps) updates its state in place.
    """
    from panto_ros.config import load_rig
    from panto_ros.physics.catenary import MODELS
    from panto_ros.physics.rig.compensation import check_shadow_line
    predictor = bridge.get('predictor') or load_rig(cfg.rig).predictor
    name = bridge.get('catenary') or cfg.catenary
    if predictor not in ('line', 'model'):
        return
    model = (model_config.load_raw('catenaries', name) or {}).get('model')
    module, cls = MODELS.get(model, (None, None))
    if module is None:
        return  # an unknown model is the loader's error, raised with the line
    try:
        check_shadow_line(getattr(importlib.import_module(module), cls), name)
    except ConfigError as exc:
        raise ConfigError(f"--rig {cfg.rig} on catenary {name!r} (model {model!r}) with "
                          f"rig_bridge's {predictor!r} predictor: refused. {exc}") from None


def _check_rig_deviation(cfg: RunConfig) -> None:
    """Refuse a line as built (``deviation``) under a rig.

    A deviation needs an FE line (the finite one; its moving window past its end in
    lockstep), and rig_bridge's shadow copy of it (the ``line`` and ``model``
    predictors, compensation.LinePredictor) is corrupted by its own predictions there:
    they restore a shallow snapshot of the line's attributes, and the FE line updates
    its state arrays in place (measured: the shadow's wire diverges within 200 steps; it
    stays exact on ``simple`` and the modal window). The predictors that step no line
    (``none``, ``taylor``) tripped contact_chatter on the virtual rig in lockstep, on
    the ideal lines too. The bridge takes ``deviation`` and
    ``seed`` (its shadow line must be the catenary node's), for when that is fixed.
    """
    if cfg.deviation is not None:
        raise ConfigError(
            f'--rig {cfg.rig} with --deviation {cfg.deviation} (rig:, deviation:): refused. '
            "A line as built is the finite FE line, and rig_bridge's shadow copy of it (the "
            "'line' and 'model' predictors) is corrupted by its own predictions on that line; "
            'run the deviation without --rig')


def _apply_given(cfg: RunConfig, run_params: dict[str, dict], overrides: list[str]) -> None:
    """Lay the run config's own node parameters (``params``) over the run's, in place."""
    for node, extra in cfg.params.items():
        if node not in run_params:
            raise ConfigError(f'params: node {node!r} is not part of this run '
                              f'({", ".join(sorted(run_params))})')
        run_params[node].update(extra)
    given = cfg.params.get('catenary', {}).get('line_overrides') or []
    if given and overrides:
        # The run's own overrides (for the keys the run config leaves open) and the
        # given ones, both: a given list alone dropped line.repeat, and the line the plan
        # had made endless ended after its configured spans.
        run_params['catenary']['line_overrides'] = list(overrides) + list(given)
    if cfg.rig and 'line_overrides' not in cfg.params.get('rig_bridge', {}):
        # The bridge's shadow line is the catenary node's line.
        run_params['rig_bridge']['line_overrides'] = list(
            run_params['catenary'].get('line_overrides') or [''])


def _instances(cfg: RunConfig, start_order: tuple[str, ...], run_params: dict[str, dict],
               waits: _Waits, bag: Path) -> list[_Instance]:
    """Return the processes in start order: one pantograph_sim and monitor per pantograph.

    With several pantographs each pantograph_sim and quality_monitor runs in namespace
    ``/pantograph_i`` with reports of its own; pantograph 1's publishes /clock.
    """
    instances = []
    for name in start_order:
        if name == 'recorder' and not cfg.record:
            continue
        if cfg.pantographs == 1 or name not in ('pantograph_sim', 'quality_monitor'):
            instances.append(_Instance(name, name, '', run_params[name]))
            continue
        for i in range(1, cfg.pantographs + 1):
            ns = f'/pantograph_{i}'
            own = dict(run_params[name])
            if name == 'pantograph_sim':
                own.update(wait_for=waits.sim(ns, clock=i == 1),
                           report_path=str(bag / f'loop_report_{i}.json'),
                           publish_clock=i == 1)
            else:
                own.update(report_path=str(bag / f'quality_report_{i}.json'))
            instances.append(_Instance(f'{name}_{i}', name, ns, own))
    return instances


def _checked_parameters(instances: list[_Instance], shipped: dict[str, Path]
                        ) -> dict[str, dict]:
    """Return every instance's merged parameters (shipped file, then the run's); checked.

    Checked against the node's table (pure data, no rclpy): every refusal at once.
    """
    errors, merged = [], {}
    for inst in instances:
        path = shipped[inst.node]
        base = _shipped_parameters(path, inst.node) if path.is_file() else {}
        merged[inst.name] = {**base, **inst.values}
        errors += [f'{inst.name}: {e}' if inst.name != inst.node else e
                   for e in node_params.validate(inst.node, merged[inst.name])]
    if errors:
        raise ConfigError('node parameters refused before start:\n  ' + '\n  '.join(errors))
    return merged


def _node_spec(cfg: RunConfig, inst: _Instance, merged: dict, shipped: Path, workdir: Path,
               disc_env: dict) -> NodeSpec:
    """Write the instance's generated parameter file; return its process."""
    generated = workdir / f'{inst.name}.yaml'
    if inst.ns:
        # A namespaced node matches its parameter file by its full name: the shipped
        # file's plain key would not reach it, so its values are merged in here.
        files, key, dump = [], f'{inst.ns}/{inst.node}', merged
    else:
        files = [shipped] if shipped.is_file() else []
        key, dump = inst.node, inst.values
    with open(generated, 'w', encoding='utf-8') as f:
        yaml.safe_dump({key: {'ros__parameters': dump}}, f, default_flow_style=False,
                       sort_keys=True)
    files.append(generated)
    ros_args = []
    if inst.ns:
        ros_args = ['-r', f'__ns:={inst.ns}']
        if inst.node == 'quality_monitor':  # one line for all: its geometry is global
            ros_args += ['-r', 'line/geometry:=/line/geometry']
    return NodeSpec(inst.name, NODE_MODULES[inst.node], files, inst.values,
                    _node_env(cfg, inst.node, disc_env), ros_args, inst.node)


def _node_env(cfg: RunConfig, node: str, disc_env: dict) -> dict:
    """Return what a node's environment adds: discovery range, priority, DDS profile."""
    env = dict(disc_env)
    if cfg.mode == 'realtime' and node in LOOP_NODES and cfg.realtime_priority > 0:
        # The whole process (DDS receive threads, executor) at SCHED_FIFO; the tick
        # thread one above (pantograph_sim's realtime_priority parameter).
        env['PANTO_RT_PRIORITY'] = str(cfg.realtime_priority)
    elif cfg.mode == 'realtime' and cfg.realtime_priority > 1 and not cfg.rig:
        # The listeners (monitor, recorder) below the loop but above every normal
        # process: their best-effort readers drop what they cannot take in time,
        # and on a loaded machine they lost up to 8 % of the samples at normal
        # scheduling, none at SCHED_FIFO (bench_soak.py, load average 14-20).
        # Not beside a rig: its loop (bridge 78 % of a core, virtual rig 35 %, catenary
        # 19 %) and the listeners (49 %) came to 181 % of this 2-core machine's CPU at
        # SCHED_FIFO, within reach of the kernel's RT throttling (95 % a CPU), which then
        # stopped every SCHED_FIFO thread for up to 72 ms: 8 bridge stalls and a stale
        # trip in a 25 s run. With the listeners at normal scheduling: 0 and 1 stall
        # (21 ms) in two runs, no trip, no loop sample lost (docs/rig.md).
        env['PANTO_RT_PRIORITY'] = str(listener_priority(cfg.realtime_priority))
    if cfg.mode == 'realtime' and not cfg.network and \
            'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ:
        # Shared memory with room for a stalled listener (the file says why).
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(model_config.config_dir()
                                                    / REALTIME_PROFILE)
    return env


def plan_from_launch_arguments(values: Mapping[str, str], workdir: Path) -> RunPlan:
    """Plan a run from launch argument texts (name -> text; empty: the config's value).

    The launch file's path to ``plan_run``: the same checks, defaults and parameters
    as ``panto run``, with errors naming the launch argument.
    """
    return plan_run(config_from_launch_arguments(values), workdir)


#: ``panto rig frf`` over the nodes: the rig and the bridge's frf task, no line.
FRF_START_ORDER = ('recorder', 'virtual_rig', 'rig_bridge')
FRF_STOP_ORDER = ('rig_bridge', 'virtual_rig', 'recorder')


@dataclass
class FrfRequest:
    """What ``panto rig frf --hardware virtual|external`` runs (the nodes' frf task)."""

    out: Path                          # the measurement file the bridge writes
    rig: str = 'virtual'
    hardware: str = 'virtual'          # 'virtual': virtual_rig runs; 'external': not
    mode: str = 'realtime'
    rate_hz: float = 1000.0
    pantograph: str = 'en50318_reference'  # the one virtual_rig simulates
    z0: float = 0.0
    fmin: float = 0.3
    fmax: float = 20.0
    points: int = 15
    max_amplitude: float = 0.02
    force_share: float = 0.25
    seed: int = 0
    bag: Path | None = None            # default: OUT's name with _bag
    record: bool = True
    overwrite: bool = False
    network: bool = False
    start_timeout: float = 120.0
    params: dict = field(default_factory=dict)  # extra ROS parameters per node


def frf_rig_time(plan, rig) -> float:
    """Return an upper bound (s) of the rig time of a stepped sine with its ramps.

    Every step dwelling ``max_dwell`` after its settling part, the first twice (its
    probe), the amplitude halved six times at most; tare, approach, ramp out and the
    drift reading at park.
    """
    steps = sum(max(plan.settle_cycles / f, plan.settle_min) + plan.max_dwell
                + max(plan.measure_cycles / f, plan.measure_min) for f in plan.freqs)
    first = plan.freqs[0]
    steps += 7 * (max(plan.settle_cycles / first, plan.settle_min) + plan.max_dwell)
    travel = abs(rig.park - plan.z0)
    ramps = travel / rig.approach_velocity + travel / rig.park_velocity + rig.hold_time
    return plan.hold + steps + ramps + 10.0 * rig.settle_time + 2.0 * rig.tare_samples / 1e3


def plan_frf(req: FrfRequest, workdir: Path, *, params_dir: Path | None = None) -> RunPlan:
    """Plan ``panto rig frf`` over the nodes; every configuration error is raised here.

    Recorder, virtual_rig (``hardware`` virtual; else the rig's own drivers) and
    rig_bridge's frf task. The bridge ends the run: it exits once parked (0), or after a
    trip (3 parked, 7 not); it writes ``req.out`` only when the test completed and the
    park was measured, and its report (``rig_report.json``) in the bag folder either way.
    """
    rig, sine, out, bag = _frf_checked(req)
    params_dir = model_config.config_dir() / 'params' if params_dir is None else params_dir
    run_id = new_run_id()
    rig_report = bag / 'rig_report.json'
    run_params = _frf_parameters(req, out, bag, run_id, rig_report)
    order = [n for n in FRF_START_ORDER if (n != 'recorder' or req.record)
             and (n != 'virtual_rig' or req.hardware == 'virtual')]
    instances = [_Instance(n, n, '', run_params[n]) for n in order]
    shipped = {n: params_dir / f'{n}.yaml' for n in NODE_MODULES}
    merged = _checked_parameters(instances, shipped)
    cfg = RunConfig(mode=req.mode, rate_hz=req.rate_hz, rig=req.rig, hardware=req.hardware,
                    network=req.network, record=req.record)
    disc_env, discovery = discovery_env(req.network)
    workdir.mkdir(parents=True, exist_ok=True)
    nodes = [_node_spec(cfg, inst, merged[inst.name], shipped[inst.node], workdir, disc_env)
             for inst in instances]
    return RunPlan(nodes=nodes, bag=bag, steps=0, duration=frf_rig_time(sine, rig),
                   mode=req.mode, line_length=0.0, report_path=bag / 'quality_report.json',
                   loop_report_path=bag / 'loop_report.json', record=req.record,
                   start_timeout=req.start_timeout, discovery=discovery,
                   notes=_frf_notes(req, rig, sine, out),
                   finishers=(RIG_FINISHER,), stop_order=FRF_STOP_ORDER, run_id=run_id,
                   network=bool(req.network), rig_report_path=rig_report,
                   hardware=req.hardware,
                   hardware_topics=HARDWARE_TOPICS + (('/rig/segment/imu',)
                                                      if rig.accelerometer else ()))


def _frf_checked(req: FrfRequest):
    """Return the rig, the stepped sine, the output file and the bag folder, checked."""
    from panto_ros.config import load_rig
    from panto_ros.physics.rig import pantograph_id as pid
    if req.hardware not in ('virtual', 'external'):
        raise ConfigError(f"--hardware must be 'virtual' or 'external', got {req.hardware!r}")
    check_value('mode', req.mode, '--mode')
    check_value('rate_hz', req.rate_hz, '--rate')
    rig = load_rig(req.rig)
    if req.hardware == 'virtual':
        model_config.load_pantograph(req.pantograph)
    try:
        sine = pid.default_plan(req.z0, req.fmin, req.fmax, req.points,
                                max_amplitude=req.max_amplitude, force_share=req.force_share)
        sine.check(rig)
    except ValueError as exc:
        raise ConfigError(f'rig frf: {exc}') from None
    out = Path(req.out).absolute()
    if out.exists() and not req.overwrite:
        raise ConfigError(f'{out} exists; pass --overwrite to replace it')
    bag = Path(req.bag) if req.bag else out.with_name(out.stem + '_bag')
    bag = bag.absolute()
    if bag.exists() and not req.overwrite:
        raise ConfigError(f'{bag} exists; choose another --bag or pass --overwrite')
    if req.record and importlib.util.find_spec(NODE_MODULES['recorder']) is None:
        raise ConfigError('the recorder node (panto_ros.nodes.recorder) is not installed; '
                          'run with --no-record')
    return rig, sine, out, bag


def _frf_parameters(req: FrfRequest, out: Path, bag: Path, run_id: str,
                    rig_report: Path) -> dict:
    """Return each node's run parameters, the request's ``params`` merged in."""
    recorded = (lambda t: True) if req.record else (lambda t: False)
    waits = _Waits(1, req.mode, recorded)
    run_params = {
        'recorder': {'bag': str(bag), 'overwrite': bool(req.overwrite), 'run_id': run_id},
        'virtual_rig': {'mode': req.mode, 'rig': req.rig, 'pantograph': req.pantograph,
                        'rate_hz': req.rate_hz, 'seed': req.seed, 'run_id': run_id,
                        'report_path': str(bag / 'rig_truth.json')},
        'rig_bridge': {
            'mode': req.mode, 'rig': req.rig, 'rate_hz': req.rate_hz, 'task': 'frf',
            'frf_path': str(out), 'frf_z0': req.z0, 'frf_fmin': req.fmin,
            'frf_fmax': req.fmax, 'frf_points': req.points,
            'frf_max_amplitude': req.max_amplitude, 'frf_force_share': req.force_share,
            'autostart': True, 'exit_on_trip': True, 'exit_when_parked': True,
            # The rig's controller (virtual_rig) and the recorder take the commands.
            'wait_for': [waits.count('rig/status', 0), waits.count('rig/actuator/command', 1)],
            'report_path': str(rig_report)},
    }
    for node, extra in req.params.items():
        if node not in run_params:
            raise ConfigError(f'params: node {node!r} is not part of this run '
                              f'({", ".join(sorted(run_params))})')
        run_params[node].update(extra)
    return run_params


def _frf_notes(req: FrfRequest, rig, sine, out: Path) -> list[str]:
    notes = [f'{len(sine.freqs)} frequencies {sine.freqs[0]:g}-{sine.freqs[-1]:g} Hz about '
             f'z0 = {sine.z0 * 1e3:g} mm on rig {rig.name!r}; rig_bridge writes {out} once '
             'the test is complete and the segment parked (measured)']
    if req.hardware == 'external':
        notes.append('--hardware external: no virtual_rig; rig_bridge waits for the rig '
                     "hardware's topics")
    if req.mode == 'realtime':
        note = rt_throttling_note(rt_throttling())
        if note is not None:
            notes.append(note)
    return notes
