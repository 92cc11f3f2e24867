"""The ROS parameters of every panto_ros node, as declarative tables.

Each parameter is one ``Param`` row (name, type, default, description, range or
choices, read-only flag, optional validator); a node's ``ParamTable`` holds its rows and
the checks across rows. ``declare`` declares a table on a node (descriptors with ranges
and read-only flags), reads the values into the table's frozen dataclass and validates
them; ``validate`` checks a dict of values against a table as pure data (no rclpy, no
node), so ``panto run`` can check every generated parameter before a node starts.
Safety-related parameters (limits, the watchdog) are read-only: ``ros2 param set``
refuses them while the node runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, make_dataclass
import math
from typing import Any, Callable, Mapping

from panto_ros.physics.contact import DEFAULT_STIFFNESS
from panto_ros.physics.params import ConfigError
from panto_ros.physics.rig.plant import FAULT_FROM, FAULTS, check_fault

MODES = ('realtime', 'lockstep')
WATCHDOG_ACTIONS = ('hold', 'zero_command')
LIMIT_PROFILES = ('en50367', 'monorail')
COMPRESSIONS = ('zstd', 'lz4', 'none')

#: Train speed (km/h) accepted by every node that takes one (catenary, pantograph_sim).
SPEED_KMH_RANGE = (0.0, 600.0)
#: Loop rate (Hz), the same on both ends of the loop.
RATE_HZ_RANGE = (10.0, 20000.0)
#: Diagnostics period (s, wall), settable at run time on every node that has one.
DIAGNOSTICS_PERIOD_RANGE = (0.05, 60.0)
#: Parameters rclpy declares on every node itself.
BUILTIN = {'use_sim_time': bool}

_TYPE_NAMES = {float: 'double', int: 'integer', bool: 'bool', str: 'string',
               list: 'string array'}


def parse_wait_for(entries) -> list[tuple[str, int]]:
    """Parse ``topic>=N`` start conditions (the nodes' ``wait_for`` parameter)."""
    out = []
    for entry in entries or []:
        entry = entry.strip()
        if not entry:
            continue
        topic, sep, count = entry.partition('>=')
        if not sep or not topic.strip():
            raise ConfigError(f'wait_for entry {entry!r}: expected "topic>=N"')
        try:
            n = int(count)
        except ValueError:
            raise ConfigError(f'wait_for entry {entry!r}: {count!r} is not an integer') from None
        out.append((topic.strip(), n))
    return out


def parse_overrides(entries) -> dict[str, Any]:
    """Parse ``key=value`` model overrides (the catenary's ``line_overrides``).

    The key is a dotted config key (``line.repeat``, ``window.moving``); the value is
    read as YAML (``true``, ``3``, ``0.5``).
    """
    import yaml
    out = {}
    for entry in entries or []:
        entry = entry.strip()
        if not entry:
            continue
        key, sep, text = entry.partition('=')
        if not sep or not key.strip():
            raise ConfigError(f'line_overrides entry {entry!r}: expected "key=value"')
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(f'line_overrides entry {entry!r}: {text!r} is not a value') \
                from None
    return out


def _overrides_ok(value) -> str | None:
    try:
        parse_overrides(value)
    except ConfigError as exc:
        return str(exc)
    return None


def _wait_for_ok(value) -> str | None:
    try:
        parse_wait_for(value)
    except ConfigError as exc:
        return str(exc)
    return None


@dataclass(frozen=True)
class Param:
    """One ROS parameter: its type (of ``default``), meaning and allowed values.

    ``type`` is float, int, bool, str or list (a string array). ``range`` is an
    inclusive (low, high) pair for numbers; ``choices`` the allowed strings.
    ``validator`` returns the reason a value is refused, or None. ``read_only`` is the
    default: a parameter changes at run time only where its row says so.
    """

    name: str
    type: type
    default: Any
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = True
    validator: Callable[[Any], str | None] | None = None

    def allowed(self) -> str:
        """Return the allowed values in words (for error messages)."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.range:
            return f'a {_TYPE_NAMES[self.type]} in [{self.range[0]:g}, {self.range[1]:g}]'
        return f'a {_TYPE_NAMES[self.type]}'

    def check(self, value) -> str | None:
        """Return why ``value`` is refused for this parameter, or None."""
        want = self.type
        if want is float:
            ok = isinstance(value, float)
        elif want is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif want is list:
            ok = isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)
        else:
            ok = isinstance(value, want)
        if not ok:
            return f'expects {self.allowed()}, got {type(value).__name__} {value!r}'
        if self.range is not None:
            lo, hi = self.range
            if not (math.isfinite(value) and lo <= value <= hi):
                return f'{value!r} is out of range: {self.allowed()}'
        if self.choices is not None and value not in self.choices:
            return f'{value!r} is not {self.allowed()}'
        if self.validator is not None:
            return self.validator(value)
        return None


@dataclass(frozen=True)
class ParamTable:
    """The parameters of one node; ``config`` is the frozen dataclass they are read into.

    ``checks`` see every value at once (name -> value) and return the reason a
    combination is refused, or None.
    """

    node: str
    rows: tuple[Param, ...]
    checks: tuple[Callable[[Mapping[str, Any]], str | None], ...] = ()
    config: type = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        cls = make_dataclass(
            ''.join(w.capitalize() for w in self.node.split('_')) + 'Params',
            [(p.name, p.type) for p in self.rows], frozen=True)
        cls.__module__ = __name__
        cls.__doc__ = f'The parameters of {self.node} as read at start.'
        object.__setattr__(self, 'config', cls)

    def __getitem__(self, name: str) -> Param:
        for p in self.rows:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in table order."""
        return tuple(p.name for p in self.rows)

    def defaults(self) -> dict[str, Any]:
        """Default value of every parameter."""
        return {p.name: _copy(p.default) for p in self.rows}


def _copy(value):
    return list(value) if isinstance(value, list) else value


def _watchdog_vs_rate(values) -> str | None:
    if values['watchdog_s'] * values['rate_hz'] < 1.0:
        return (f'watchdog_s={values["watchdog_s"]:g} is shorter than one tick '
                f'(1/rate_hz = {1.0 / values["rate_hz"]:g} s)')
    return None


def _diagnostics_period() -> Param:
    return Param('diagnostics_period_s', float, 1.0, 'Diagnostics period (s, wall).',
                 range=DIAGNOSTICS_PERIOD_RANGE, read_only=False)


#: The seed of a geometry deviation: -1 takes the deviation file's own ``seed:``.
SEED_RANGE = (-1, 2 ** 31 - 1)


def _deviation_rows(line: str) -> tuple[Param, Param]:
    """Return the ``deviation`` and ``seed`` rows: the line as built (config.load_catenary)."""
    return (
        Param('deviation', str, '', f'Geometry deviation of {line} as built (an FE line, '
              'finite or its moving window): shipped name (config/deviations) or YAML path; '
              'empty: as designed.'),
        Param('seed', int, -1, "Seed of the deviation's random parts; -1: the deviation "
              "file's own seed:.", range=SEED_RANGE))


def deviation_of(cfg) -> dict[str, Any]:
    """Return ``load_catenary``'s deviation arguments from a node's ``deviation`` and ``seed``."""
    return {'deviation': cfg.deviation or None, 'seed': cfg.seed if cfg.seed >= 0 else None}


def _seed_needs_deviation(values) -> str | None:
    if values['seed'] >= 0 and not values['deviation']:
        return (f'seed={values["seed"]} draws a geometry deviation: give the deviation '
                'parameter too')
    return None


def _run_id() -> Param:
    return Param('run_id', str, '', 'Id of the run this node belongs to (panto run '
                 'generates one); written into its reports and the line geometry.')


def _mode(text: str = 'Loop mode (sets the stream QoS).') -> Param:
    return Param('mode', str, 'realtime', text, choices=MODES)


PANTOGRAPH_SIM = ParamTable('pantograph_sim', (
    _mode('Loop mode.'),
    Param('pantograph', str, 'en50318_reference',
          'Pantograph model config: shipped name or YAML path.'),
    Param('rate_hz', float, 1000.0, "Tick rate (Hz); must equal the catenary node's.",
          range=RATE_HZ_RANGE),
    Param('substeps', int, 4, 'Runge-Kutta sub-steps per tick.', range=(1, 64)),
    Param('exact', bool, True, 'Exact (matrix exponential) tick for linear models.'),
    Param('speed_kmh', float, 0.0, 'Train speed (km/h) for speed-dependent pantograph '
          "loads (aerodynamic uplift); equal to the catenary's. 0: the model's own "
          'default.', range=SPEED_KMH_RANGE),
    Param('contact_stiffness', float, DEFAULT_STIFFNESS,
          'Penalty contact stiffness (N/m); EN 50318: 50 kN/m.', range=(1.0, 1e8)),
    Param('contact_damping', float, 0.0, 'Penalty contact damping (N s/m).',
          range=(0.0, 1e5)),
    Param('duration_s', float, 0.0, 'Simulated seconds to run, then exit; 0 runs until '
          'stopped.', range=(0.0, 1e6)),
    Param('watchdog_s', float, 0.05, 'Age (s) beyond which the wire state is stale '
          '(safety: read-only).', range=(1e-3, 60.0)),
    Param('watchdog_action', str, 'zero_command', 'Safe behaviour on a stale wire state '
          '(safety: read-only).', choices=WATCHDOG_ACTIONS),
    Param('command_limit', float, 1000.0, 'Largest accepted |actuator command| (N) '
          '(safety: read-only).', range=(0.0, 1e5)),
    Param('wait_for', list, ['contact_force>=1'],
          'Start conditions "topic>=N": matched subscriptions on a topic this node '
          'publishes (or subscriptions in the graph for other topics).',
          validator=_wait_for_ok),
    Param('retry_s', float, 0.5, 'Re-send an unanswered contact_force after (s, wall).',
          range=(0.01, 60.0), read_only=False),
    Param('handshake_retry_s', float, 5.0,
          'Re-send the unanswered t0 contact_force after (s, wall). The catenary holds t0 '
          'until its own listeners have matched, which can take seconds on a loaded '
          'machine; every re-send is a sample in the recordings.', range=(0.01, 600.0),
          read_only=False),
    Param('start_timeout_s', float, 0.0, 'Give up if the loop has not closed after (s, '
          'wall); 0 waits for ever.', range=(0.0, 3600.0)),
    Param('max_lag_ticks', int, 100, 'Realtime backlog (ticks) dropped as a slip '
          '(a limit: read-only).', range=(1, 100000)),
    Param('realtime_priority', int, 0, 'SCHED_FIFO priority of the tick thread (1-99; '
          '0: normal scheduling). Needs CAP_SYS_NICE; refused quietly with a warning.',
          range=(0, 99)),
    Param('spin_us', float, 150.0, 'Realtime: the tick thread sleeps until this long before '
          'each deadline, then busy-waits to it (us of CPU per tick; 0: sleep only).',
          range=(0.0, 1000.0)),
    Param('lock_memory', bool, True, 'Realtime: mlockall the process when allowed '
          '(CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK); refused with a warning.'),
    _diagnostics_period(),
    Param('report_path', str, '', 'Loop timing report (JSON) written at exit; empty: '
          'none.'),
    Param('frame_id', str, 'panhead', 'header.frame_id of the published samples.'),
    Param('publish_clock', bool, True, 'Lockstep: publish /clock (one pantograph of several '
          'does).'),
    _run_id(),
), checks=(_watchdog_vs_rate,))

CATENARY = ParamTable('catenary', (
    _mode(),
    Param('catenary', str, 'simple', 'Catenary model config: shipped name or YAML path.'),
    Param('line_overrides', list, [''], 'Model config overrides "key=value" (YAML value), '
          'e.g. "line.repeat=true" (the spans repeated without end) or "window.moving=true" '
          '(the FE line as a moving window).', validator=_overrides_ok),
    *_deviation_rows('the line'),
    Param('speed_kmh', float, 250.0, 'Train speed (km/h).', range=SPEED_KMH_RANGE),
    Param('start_position', float, 0.0, 'Contact point position at t0 (m along the line); '
          "with several pantographs, pantograph 1's (the leading one).", range=(0.0, 1e6)),
    Param('pantographs', int, 1, 'Pantographs on the line. Above 1, pantograph i talks on '
          'pantograph_i/contact_force, pantograph_i/wire/excitation and '
          'pantograph_i/train/odometry (its own contact point); the line couples them.',
          range=(1, 8)),
    Param('spacing', float, 200.0, 'Distance (m) from each pantograph to the next one '
          'behind it.', range=(1.0, 1e4)),
    Param('rate_hz', float, 1000.0, "Step rate (Hz); must equal the pantograph's.",
          range=RATE_HZ_RANGE),
    Param('speed_ramp_m', float, 0.0, 'The train accelerates uniformly from rest to '
          'speed_kmh over this distance (m; a rig ramp-in); 0: at speed from t0.',
          range=(0.0, 1e5)),
    Param('wait_for', list, [''], 'Conditions "topic>=N" (matched subscriptions on a topic '
          'this node publishes) before the first answer.', validator=_wait_for_ok),
    Param('realtime_priority', int, 0, 'SCHED_FIFO priority of the node (1-99; 0: normal '
          'scheduling). Needs CAP_SYS_NICE.', range=(0, 99)),
    _diagnostics_period(),
    Param('frame_id', str, 'track', 'Frame of odometry and markers: x along the track.'),
    Param('report_path', str, '', 'Line report (JSON: per-sample cost, counters) written '
          'at exit; empty: none.'),
    _run_id(),
), checks=(_seed_needs_deviation,))

QUALITY_MONITOR = ParamTable('quality_monitor', (
    _mode(),
    Param('limit_profile', str, 'en50367', 'Limits the diagnostics check.',
          choices=LIMIT_PROFILES, read_only=False),
    Param('window_length', float, 0.0, 'Sliding window (m); 0: one span of the line.',
          range=(0.0, 1e5)),
    Param('offline_threshold', float, 0.0, 'A sample at or below this force (N) is '
          'off-line.', range=(0.0, 1e4)),
    _diagnostics_period(),
    Param('report_path', str, '', 'JSON report written at shutdown; empty: none.'),
    Param('print_report', bool, True, 'Print the report on stdout at shutdown.',
          read_only=False),
    Param('filter_hz', float, 20.0, "Low-pass cut-off (Hz) of the final report's "
          'statistics, as panto analyze applies it (its --filter); 0: unfiltered.',
          range=(0.0, 1000.0)),
    Param('poll_period_s', float, 0.005, 'How often the queued contact_force and '
          'train/odometry samples are taken (s); the subscriptions are polled, not waited '
          'on. The queues hold 1 s (realtime) or 10 s (lockstep) of samples.',
          range=(0.0002, 0.5)),
    _run_id(),
))

#: A recorder holds latched topics until its start topics match (the loop's start
#: signal). A run stopped before that would lose them, their publishers gone first:
#: ``panto run`` sends the recorder this signal before it stops any node, and the
#: recorder answers with ``HELD_RECORDED`` once the held topics' latched samples are in.
RELEASE_HELD_SIGNAL = 'SIGUSR1'
HELD_RECORDED = 'held latched topics recorded'
#: The recorder's line once nothing is held any more (the loop may start).
HELD_RELEASED = 'subscribing the latched topics (the loop may start)'


RECORDER = ParamTable('recorder', (
    Param('bag', str, '', 'Output bag folder (metadata.yaml + <folder>_0.mcap); empty: '
          'panto_bag_<UTC date-time> in the working directory.'),
    Param('topics', list, [], 'Topics to record; empty: every topic not excluded.'),
    Param('exclude', list, [], 'Topics never recorded (exact names or fnmatch patterns).'),
    Param('overwrite', bool, False, 'Replace an existing bag folder instead of refusing.'),
    Param('discovery_period_s', float, 0.5, 'How often to look for new topics (s).',
          range=(0.001, 3600.0), read_only=False),
    Param('queue_depth', int, 10000, 'Keep-last depth of each subscription (samples); '
          'it must hold what arrives in a poll period.', range=(1, 10_000_000)),
    Param('poll_period_s', float, 0.005, 'How often the queued samples of every topic are '
          'taken and written (s).', range=(0.0002, 1.0), read_only=False),
    Param('compression', str, 'zstd', 'MCAP chunk compression.', choices=COMPRESSIONS),
    Param('flush_period_s', float, 1.0, 'Close the open chunk and refresh metadata.yaml '
          'this often (s).', range=(0.01, 3600.0)),
    Param('start_topics', list, [''], 'Topics to be recording (subscribed and matched to '
          "their publishers on the recorder's side) before the hold_topics are "
          'subscribed; panto run lists the loop streams. Empty: none.'),
    Param('hold_topics', list, [''], 'Latched topics subscribed only once every start topic '
          'is recorded; panto run: /line/geometry, whose subscriptions the loop waits for. '
          'Empty: none.'),
    _diagnostics_period(),
    _run_id(),
))

RIG_PREDICTORS = ('', 'none', 'taylor', 'line', 'model')
RIG_TASKS = ('loop', 'frf')

#: rig_bridge. The envelope is not in this table: it comes from the rig config and is
#: declared as read-only ``limits.<name>`` parameters (``limit_rows``) when the node
#: starts, so nothing can set it, not even a parameter file.
RIG_BRIDGE = ParamTable('rig_bridge', (
    _mode(),
    Param('rig', str, 'virtual', 'Rig config: shipped name (config/rigs) or YAML path.'),
    Param('rate_hz', float, 1000.0, "Line rate (Hz); equal to the catenary's.",
          range=RATE_HZ_RANGE),
    Param('predictor', str, '', "Compensation predictor; empty: the rig config's.",
          choices=RIG_PREDICTORS),
    Param('catenary', str, '', "Catenary config of the 'line' and 'model' predictors' "
          "shadow line (the catenary node's)."),
    Param('line_overrides', list, [''], "The catenary node's line_overrides (the shadow line "
          'must be the same line).', validator=_overrides_ok),
    *_deviation_rows("the shadow line: the catenary node's"),
    Param('pantograph', str, '', "Pantograph model of the 'model' predictor: the config of "
          'the pantograph on the rig (or its identified model), name or YAML path.'),
    Param('contact_stiffness', float, DEFAULT_STIFFNESS, "Contact stiffness of the 'model' "
          "predictor's pantograph model (N/m).", range=(1.0, 1e8)),
    Param('speed_kmh', float, 0.0, "Train speed (km/h), the catenary node's (for the 'line' "
          "and 'model' predictors).", range=SPEED_KMH_RANGE),
    Param('start_position', float, 0.0, "Start position (m), the catenary node's.",
          range=(0.0, 1e6)),
    Param('duration_s', float, 0.0, 'Closed-loop simulated seconds, then ramp out and '
          'park; 0 runs until deactivated.', range=(0.0, 1e6)),
    Param('autostart', bool, False, 'Configure and activate by itself (panto run); false: '
          'a lifecycle manager drives it.'),
    Param('exit_on_trip', bool, False, 'Exit with code 3 once parked after a trip.'),
    Param('exit_when_parked', bool, False, 'Exit once parked at the end of the run '
          '(duration_s).'),
    Param('wait_for', list, ['contact_force>=1'],
          'Autostart: configure and activate once these hold ("topic>=N": matched '
          'subscriptions on a topic this node publishes, or subscriptions in the graph for '
          'other topics).',
          validator=_wait_for_ok),
    Param('lockstep_timeout_s', float, 5.0, 'Lockstep: a hardware answer overdue by this '
          'wall time is stale (safety: read-only).', range=(0.01, 600.0)),
    Param('joint', str, 'wire_segment', 'Joint of the segment actuator in the state.'),
    Param('command_lag', int, -1, 'Rig ticks after the sample it answers that a loop '
          "command acts from, as the compensation assumes: -1, the mode's (realtime 1, "
          "the rig's next tick; lockstep 0). The command echo measures it (rig report, "
          'command_latency).', range=(-1, 10)),
    Param('adapt_command_lag', bool, True, 'While the loop runs on a rig that echoes its '
          'commands, count on the lag they are measured to act with (the median of each '
          "second's, up to 3 ticks) instead of command_lag; each change in the rig report."),
    Param('diagnostics_period_s', float, 1.0, 'Diagnostics period (s, wall).',
          range=DIAGNOSTICS_PERIOD_RANGE),
    Param('report_path', str, '', 'Report (JSON) written at exit; empty: none.'),
    Param('frame_id', str, 'panhead', 'header.frame_id of contact_force.'),
    Param('task', str, 'loop', "'loop': close the loop with the catenary; 'frf': no "
          "catenary, the pantograph's stepped-sine frequency response through the segment "
          '(panto rig frf), then park.', choices=RIG_TASKS),
    Param('frf_path', str, '', 'frf task: the measurement file (YAML, what panto rig fit '
          'reads) written at exit when the test completed and the park was measured; '
          'empty: none.'),
    Param('frf_z0', float, 0.0, 'frf task: static contact height of the segment (m).',
          range=(-10.0, 10.0)),
    Param('frf_fmin', float, 0.3, 'frf task: lowest frequency (Hz).', range=(1e-3, 1e3)),
    Param('frf_fmax', float, 20.0, 'frf task: highest frequency (Hz).', range=(1e-3, 1e3)),
    Param('frf_points', int, 15, 'frf task: log-spaced frequencies (3 at least: panto rig '
          "fit's file).", range=(3, 1000)),
    Param('frf_max_amplitude', float, 0.02, 'frf task: largest segment amplitude (m).',
          range=(1e-5, 1.0)),
    Param('frf_force_share', float, 0.25, 'frf task: largest force amplitude over the '
          'static force.', range=(1e-3, 0.79)),
), checks=(_seed_needs_deviation,))

def _fault_name_ok(value) -> str | None:
    if value and value not in FAULTS:
        return f'unknown fault {value!r}; known: "" (none), {", ".join(FAULTS)}'
    return None


def _fault_ok(values) -> str | None:
    return check_fault(values['fault'], values['fault_at_s'], values['fault_value'],
                       values['fault_from'])


def _config_or(low: float | None, what: str) -> Callable[[float], str | None]:
    """Return the validator of an override whose -1 means "the rig config's value"."""
    def check(value) -> str | None:
        if value == -1.0 or (value >= low if low is not None else value > 0.0):
            return None
        return f"expects -1 (the rig config's) or {what}, got {value!r}"
    return check


VIRTUAL_RIG = ParamTable('virtual_rig', (
    _mode(),
    Param('rig', str, 'virtual', 'Rig config: shipped name (config/rigs) or YAML path.'),
    Param('pantograph', str, 'en50318_reference', 'Pantograph model config on the rig.'),
    Param('speed_kmh', float, 0.0, 'Train speed (km/h) for speed-dependent pantograph '
          "loads (0: the model's default).", range=SPEED_KMH_RANGE),
    Param('rate_hz', float, 1000.0, 'Sample rate of the rig (Hz).', range=RATE_HZ_RANGE),
    Param('substeps', int, 4, 'Sub-steps per sample (actuator, pantograph, load cell).',
          range=(1, 64)),
    Param('seed', int, 0, 'Seed of the load-cell noise.', range=(0, 2 ** 31 - 1)),
    Param('contact_stiffness', float, DEFAULT_STIFFNESS, 'Penalty contact stiffness (N/m) '
          'of the panhead on the segment and on its stop.', range=(1.0, 1e8)),
    Param('gravity', bool, True, 'Weight of the segment on the load cell.'),
    Param('joint', str, 'wire_segment', 'Joint name of the segment actuator.'),
    Param('realtime_priority', int, 0, 'SCHED_FIFO priority of the tick thread (0: normal '
          'scheduling).', range=(0, 99)),
    Param('max_lag_ticks', int, 5, 'Realtime, without time_runs_on: a backlog of more '
          "ticks is dropped (the rig's time pauses).", range=(1, 100000)),
    Param('time_runs_on', bool, False, "Realtime: the rig's time runs on while its process "
          "is not scheduled, as a real rig's does: the plant is integrated over the missed "
          'ticks on the last command and only the newest sample is published (what a '
          'ros2_control loop does after an overrun). false: a backlog beyond max_lag_ticks '
          "is dropped and the rig's time pauses."),
    Param('fault', str, '', 'Fault to play (read-only): "" none, ' + ', '.join(
          f'{k} ({v})' for k, v in FAULTS.items()) + '.',
          validator=_fault_name_ok),
    Param('fault_at_s', float, 0.0, "Rig time (s) of the fault's onset, counted from "
          'fault_from (0: from the start).', range=(0.0, 1e6)),
    Param('fault_value', float, 0.0, 'The amount of a fault that needs one: offset_drift '
          'N/s, burst and stall s.', range=(-1e6, 1e6)),
    Param('fault_from', str, 'start', "What fault_at_s counts from: the rig's start, the "
          "segment's first move down from its start height (the approach), or the "
          "panhead's first contact with the segment.", choices=FAULT_FROM),
    Param('echo_command', bool, True, 'Echo in rig/actuator/state, as the joint '
          "'<joint>/command', the command the rig applied over the period each sample "
          'ends (position; velocity: the velocity command of a position-velocity '
          "interface, else 0), as a ros2_control hardware interface exports its command "
          'as a state interface; false: the state has the segment joint only.'),
    Param('publish_truth', bool, True, 'Publish rig/truth (sensor_msgs/JointState, every '
          'sample): what no sensor reports, the true segment height, velocity and contact '
          'force (effort) and the panhead height and velocity.'),
    Param('report_path', str, '', 'Report (JSON) written at exit: the true contact force '
          'and segment position, and the fault as played; empty: none.'),
    Param('truth_record_path', str, '', 'Written at exit (numpy .npy, one row per sample: '
          'index, true contact force N, true segment height m): the whole truth, which a '
          'loaded recorder may not keep (bench/bench_rig_truth.py); empty: none.'),
    _run_id(),
    Param('diagnostics_period_s', float, 1.0, 'Diagnostics period (s, wall).',
          range=DIAGNOSTICS_PERIOD_RANGE),
    Param('frame_id', str, 'rig_load_cell', 'header.frame_id of the load cell.'),
    # The wrong rig (issue 22): what the rig simulates may differ from what the bridge is
    # told (its pantograph model, the rig config's actuator and segment).
    *(Param(f'{stage}_{what}_factor', float, 1.0, f'Factor on the {word} of the '
            f"pantograph's {where} (1: as its config says): the pantograph on the rig off "
            'from its model.', range=(0.1, 10.0))
      for stage, where in (('head', 'top body (the panhead)'),
                           ('frame', 'lowest body (the frame)'))
      for what, word in (('mass', 'mass'), ('stiffness', 'spring to the body below'),
                         ('damping', 'damper to the body below'))),
    Param('actuator_delay_s', float, -1.0, "The simulated actuator's delay (s; -1: the rig "
          "config's), when it is not the one the bridge is told.", range=(-1.0, 0.1),
          validator=_config_or(0.0, 'a delay >= 0 s')),
    Param('actuator_natural_hz', float, -1.0, "The simulated actuator's natural frequency "
          "(Hz; -1: the rig config's).", range=(-1.0, 10000.0),
          validator=_config_or(None, 'a frequency > 0 Hz')),
    Param('actuator_damping', float, -1.0, "The simulated actuator's damping ratio (-1: the "
          "rig config's).", range=(-1.0, 10.0), validator=_config_or(None, 'a ratio > 0')),
    Param('segment_mass_kg', float, -1.0, "The simulated wire segment's mass (kg; -1: the "
          "rig config's).", range=(-1.0, 100.0), validator=_config_or(None, 'a mass > 0 kg')),
), checks=(_fault_ok,))


def limit_rows(limits: Mapping[str, float]) -> tuple[Param, ...]:
    """Read-only ``limits.<name>`` rows holding a rig config's envelope."""
    return tuple(Param(f'limits.{k}', float, float(v), f'Envelope ({k}), from the rig '
                       'config; read-only at run time.') for k, v in limits.items())


#: Every node's table by node name.
TABLES = {t.node: t for t in (PANTOGRAPH_SIM, CATENARY, QUALITY_MONITOR, RECORDER,
                              RIG_BRIDGE, VIRTUAL_RIG)}


def _table(table: ParamTable | str) -> ParamTable:
    if isinstance(table, ParamTable):
        return table
    try:
        return TABLES[table]
    except KeyError:
        raise ConfigError(f'unknown node {table!r}; known: {", ".join(TABLES)}') from None


def validate(table: ParamTable | str, values: Mapping[str, Any]) -> list[str]:
    """Check ``values`` (name -> value) against a node's table, as pure data.

    Names missing from ``values`` take their defaults (for the checks across
    parameters). Returns one message per problem, each naming the node, the parameter
    and what it allows; [] when every value is accepted. Needs no rclpy.
    """
    t = _table(table)
    errors = []
    merged = t.defaults()
    for name, value in values.items():
        if name in BUILTIN:
            if not isinstance(value, BUILTIN[name]):
                errors.append(f'{t.node}: parameter {name!r} expects a '
                              f'{_TYPE_NAMES[BUILTIN[name]]}, got {value!r}')
            continue
        try:
            row = t[name]
        except KeyError:
            errors.append(f'{t.node}: unknown parameter {name!r}; known: '
                          f'{", ".join(t.names)}')
            continue
        reason = row.check(value)
        if reason:
            errors.append(f'{t.node}: parameter {name!r}: {reason}')
        else:
            merged[name] = value
    if not errors:
        for check in t.checks:
            reason = check(merged)
            if reason:
                errors.append(f'{t.node}: {reason}')
    return errors


def check(table: ParamTable | str, values: Mapping[str, Any]) -> None:
    """Raise ConfigError listing every problem ``validate`` finds in ``values``."""
    errors = validate(table, values)
    if errors:
        raise ConfigError('\n'.join(errors))


def descriptor(p: Param):
    """Return the ParameterDescriptor of a row (type, range, read-only)."""
    from rcl_interfaces.msg import (
        FloatingPointRange,
        IntegerRange,
        ParameterDescriptor,
        ParameterType,
    )
    kinds = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
             bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
             list: ParameterType.PARAMETER_STRING_ARRAY}
    text = p.description
    if p.choices:
        text = f'{text} One of: {", ".join(p.choices)}.'
    d = ParameterDescriptor(name=p.name, type=kinds[p.type], description=text,
                            read_only=p.read_only)
    if p.range is not None:
        lo, hi = p.range
        if p.type is int:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def declare(node, table: ParamTable | str):
    """Declare a table's parameters on ``node``, read and validate them.

    Returns the table's frozen dataclass of the values. A value the parameter file
    gives that the table refuses raises ConfigError naming the node and parameter
    (rclpy's own type and range errors are ParameterException).
    """
    from rclpy.exceptions import ParameterUninitializedException
    from rclpy.parameter import Parameter
    t = _table(table)
    for p in t.rows:
        # An empty list has no ROS type of its own: declare the array type instead (the
        # parameter is then unset unless a file gives it).
        default = Parameter.Type.STRING_ARRAY if p.type is list and not p.default \
            else _copy(p.default)
        node.declare_parameter(p.name, default, descriptor(p))
    values = {}
    for p in t.rows:
        try:
            value = node.get_parameter(p.name).value
        except ParameterUninitializedException:  # an array declared by type, not set
            value = _copy(p.default)
        if p.type is list:
            value = [str(v) for v in (value or [])]
        values[p.name] = value
    check(t, values)
    return t.config(**values)


def on_set(table: ParamTable | str, current: Callable[[], Mapping[str, Any]],
           apply: Callable[[str, Any], None]):
    """Return an on-set-parameters callback that validates, then applies, new values.

    ``current`` gives the values now in force (for the checks across parameters),
    ``apply(name, value)`` takes each accepted one. Read-only parameters never reach
    it: rclpy refuses them first. A refusal names the parameter and its allowed values.
    """
    from rcl_interfaces.msg import SetParametersResult
    t = _table(table)

    def callback(params):
        changes = {p.name: p.value for p in params if p.name in t.names}
        errors = validate(t, {**current(), **changes})
        if errors:
            return SetParametersResult(successful=False, reason='; '.join(errors))
        for name, value in changes.items():
            apply(name, value)
        return SetParametersResult(successful=True)
    return callback
