"""The rig configuration: actuator, segment, load cell, compensation, envelope, ramps.

Built from the mapping of one rig file (``config/rigs/NAME.yaml``, read by
:func:`panto_ros.config.load_rig`; ``source:`` cites or states every value) through
:class:`panto_ros.physics.params.ParamReader`, so an unknown key, a missing value or a
non-physical one is an error naming the key and the file. The
envelope is checked for consistency here (the park position inside the stroke, the
ramp speeds inside the velocity limit), so a rig config that would let a ramp trip
the envelope is refused before anything moves.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math

from panto_ros.physics.params import ConfigError, ParamReader

PREDICTORS = ('none', 'taylor', 'line', 'model')


#: What a segment accelerometer's signal passes before it is sampled.
ACCELEROMETER_FILTERS = ('raw', 'load_cell')
#: What an actuator's controller can take as its command (ActuatorModel.command_interface).
COMMAND_INTERFACES = ('position', 'position_velocity')


@dataclass(frozen=True)
class ActuatorModel:
    """Position actuator: pure delay, then a second-order closed-loop response."""

    delay: float             # s, pure transport delay of the command
    natural_hz: float        # Hz, natural frequency of the closed position loop
    damping: float           # 1, damping ratio of that loop
    stroke: tuple[float, float]  # m, mechanical end stops (segment height)
    velocity_limit: float    # m/s, saturation of the actuator speed
    # What the actuator's controller takes on rig/actuator/command: 'position' (data[0],
    # held until the next) or 'position_velocity' (data[0] and the velocity data[1],
    # interpolated at the hardware's rate: .actuator.Actuator.command).
    command_interface: str = 'position'

    @property
    def omega(self) -> float:
        """Natural frequency (rad/s)."""
        return 2.0 * math.pi * self.natural_hz


@dataclass(frozen=True)
class LoadCellModel:
    """Strain-gauge load cell: offset, first-order low-pass, white noise at the sample."""

    offset: float            # N, zero error of the unloaded cell
    noise_rms: float         # N, rms of the white noise on each sample
    cutoff_hz: float         # Hz, corner of the first-order amplifier low-pass


@dataclass(frozen=True)
class Limits:
    """The safety envelope; read-only at run time (the node never changes it)."""

    stroke: tuple[float, float]  # m, allowed segment heights (inside the end stops)
    velocity: float          # m/s, largest |segment velocity|
    acceleration: float      # m/s^2, largest |segment acceleration|
    force_max: float         # N, contact force above this ...
    force_time: float        # s, ... for longer than this trips
    contact_min: float       # N, contact force below this counts as loss of contact ...
    contact_loss_time: float  # s, ... for longer than this trips
    stale_s: float           # s, a hardware sample older than this trips
    # Checks that the hardware does what it is told (physics.rig.supervision):
    follow_error: float = 0.005   # m, measured segment off the actuator model's response ...
    follow_time: float = 0.05     # s, ... for longer than this trips not_following
    park_tolerance: float = 0.002  # m, measured segment this close to park counts as parked
    park_timeout: float = 2.0     # s, after the command reached park, else: not parked
    offset_drift: float = 0.02    # 1, load-cell drift at park beyond this share of the
    #                               static force degrades the run
    bridge_stall: float = 0.1     # s, the bridge itself running nothing this long trips
    chatter_count: int = 3        # contact losses, each ended by a landing, ...
    chatter_window: float = 0.25  # s, ... within this window trip contact_chatter


@dataclass(frozen=True)
class RigConfig:
    """Everything about one rig (see config/rigs/*.yaml for the meaning and sources)."""

    name: str
    actuator: ActuatorModel
    segment_mass: float      # kg, mass between the load cell and the contact
    load_cell: LoadCellModel
    predictor: str           # none | taylor | line | model
    rolloff_hz: float        # Hz, roll-off of the inverse actuator dynamics
    horizon_extra: float     # s, added to the prediction horizon (force-path lags)
    force_trend: float       # 1, line predictor: share of the last force increment extrapolated
    park: float              # m, segment height when parked (clear of the pantograph)
    approach_velocity: float  # m/s, park -> contact and back
    hold_time: float         # s, a trip holds the command this long before parking
    park_velocity: float     # m/s, speed of the move to park after a trip
    tare_samples: int        # load-cell samples averaged for the tare
    settle_time: float       # s, at contact before the loop closes ...
    settle_band: float       # N, ... with the force this steady (peak to peak)
    speed_ramp: float        # m, the train speed ramps from 0 to the run speed over this
    pantograph_stop: float   # m, virtual rig: upper stop of the panhead
    limits: Limits
    # An accelerometer on the segment (rig/segment/imu): the inertia correction uses
    # its reading instead of the actuator model's estimate.
    accelerometer: bool = False
    # What the accelerometer's signal passes before it is sampled: 'raw' (nothing, the
    # bridge filters the samples as the cell filters the force) or 'load_cell' (the load
    # cell's own conditioning low-pass, as matched amplifier channels or an
    # acceleration-compensated load cell give it: the bridge takes it as it is).
    accelerometer_filter: str = 'raw'
    # model predictor: the model's panhead is put where the measured force says the
    # real one is (compensation.PantographPredictor; robust to a pantograph off its model).
    head_from_force: bool = False

    def with_actuator(self, **changes) -> 'RigConfig':
        """Return a copy with some actuator values changed (fidelity studies)."""
        return replace(self, actuator=replace(self.actuator, **changes))

    def with_values(self, **changes) -> 'RigConfig':
        """Return a copy with some top-level values changed."""
        return replace(self, **changes)

    def limits_dict(self) -> dict:
        """Return the envelope as a flat mapping (diagnostics, reports)."""
        out = {}
        for f in fields(self.limits):
            v = getattr(self.limits, f.name)
            if isinstance(v, tuple):
                out[f'{f.name}_min'], out[f'{f.name}_max'] = v
            else:
                out[f.name] = v
        return out


def _pair(p: ParamReader, key: str) -> tuple[float, float]:
    v = p.vector(key, length=2)
    if not v[0] < v[1]:
        raise ConfigError(f'{p.where}: {key!r} must be [lower, upper] with lower < upper, '
                          f'got {v.tolist()}')
    return float(v[0]), float(v[1])


def rig_from_mapping(data, where: str, name: str = '') -> RigConfig:
    """Build a :class:`RigConfig` from a parsed rig file (``source`` required)."""
    top = ParamReader(data, where)
    top.string('source')
    top.string('description', '')
    actuator = _actuator(top.section('actuator'))
    s = top.section('segment')
    mass = s.number('mass', nonneg=True)
    accelerometer = s.boolean('accelerometer', False)
    accelerometer_filter = s.string('accelerometer_filter', 'raw',
                                    choices=ACCELEROMETER_FILTERS)
    s.done()
    c = top.section('load_cell')
    cell = LoadCellModel(offset=c.number('offset'), noise_rms=c.number('noise_rms', nonneg=True),
                         cutoff_hz=c.number('cutoff', positive=True))
    c.done()
    compensation = _compensation(top.section('compensation'))
    ramps = _ramps(top.section('ramps'))
    v = top.section('virtual')
    stop = v.number('pantograph_stop')
    v.done()
    limits = _limits(top.section('limits'))
    top.done()
    _check_envelope(where, actuator, limits, ramps, stop)
    return RigConfig(name=name, actuator=actuator, segment_mass=mass, load_cell=cell,
                     **compensation, **ramps, pantograph_stop=stop, limits=limits,
                     accelerometer=accelerometer, accelerometer_filter=accelerometer_filter)


def _actuator(a: ParamReader) -> ActuatorModel:
    actuator = ActuatorModel(
        delay=a.number('delay', nonneg=True, maximum=0.1),
        natural_hz=a.number('natural_frequency', positive=True),
        damping=a.number('damping', positive=True, maximum=5.0),
        stroke=_pair(a, 'stroke'),
        velocity_limit=a.number('velocity_limit', positive=True),
        command_interface=a.string('command_interface', 'position',
                                   choices=COMMAND_INTERFACES))
    a.done()
    return actuator


def _compensation(k: ParamReader) -> dict:
    """Return the ``compensation`` section as RigConfig fields."""
    out = dict(predictor=k.string('predictor', choices=PREDICTORS),
               rolloff_hz=k.number('rolloff', positive=True),
               horizon_extra=k.number('horizon_extra', 0.0, nonneg=True, maximum=0.05),
               force_trend=k.number('force_trend', 0.0, nonneg=True, maximum=1.0),
               head_from_force=k.boolean('head_from_force', False))
    k.done()
    return out


def _ramps(r: ParamReader) -> dict:
    """Return the ``ramps`` section as RigConfig fields."""
    out = dict(park=r.number('park'),
               approach_velocity=r.number('approach_velocity', positive=True),
               hold_time=r.number('hold_time', nonneg=True),
               park_velocity=r.number('park_velocity', positive=True),
               tare_samples=r.integer('tare_samples', minimum=1),
               settle_time=r.number('settle_time', nonneg=True),
               settle_band=r.number('settle_band', positive=True),
               speed_ramp=r.number('speed_ramp', 0.0, nonneg=True))
    r.done()
    return out


def _limits(e: ParamReader) -> Limits:
    limits = Limits(
        stroke=_pair(e, 'stroke'), velocity=e.number('velocity', positive=True),
        acceleration=e.number('acceleration', positive=True),
        force_max=e.number('force_max', positive=True),
        force_time=e.number('force_time', nonneg=True),
        contact_min=e.number('contact_min', nonneg=True),
        contact_loss_time=e.number('contact_loss_time', nonneg=True),
        stale_s=e.number('stale', positive=True),
        follow_error=e.number('follow_error', Limits.follow_error, positive=True),
        follow_time=e.number('follow_time', Limits.follow_time, nonneg=True),
        park_tolerance=e.number('park_tolerance', Limits.park_tolerance, positive=True),
        park_timeout=e.number('park_timeout', Limits.park_timeout, positive=True),
        offset_drift=e.number('offset_drift', Limits.offset_drift, positive=True),
        bridge_stall=e.number('bridge_stall', Limits.bridge_stall, positive=True),
        chatter_count=e.integer('chatter_count', Limits.chatter_count, minimum=2),
        chatter_window=e.number('chatter_window', Limits.chatter_window, positive=True))
    e.done()
    return limits


def _check_envelope(where: str, actuator: ActuatorModel, limits: Limits, ramps: dict,
                    stop: float) -> None:
    """Refuse an envelope a ramp would trip, or one the actuator cannot hold."""
    lo, hi = limits.stroke
    park = ramps['park']
    if lo < actuator.stroke[0] or hi > actuator.stroke[1]:
        raise ConfigError(f'{where}: limits.stroke {list(limits.stroke)} must lie inside the '
                          f'actuator stroke {list(actuator.stroke)}')
    if not lo <= park <= hi:
        raise ConfigError(f'{where}: ramps.park = {park:g} m is outside limits.stroke '
                          f'{list(limits.stroke)}')
    for key in ('approach_velocity', 'park_velocity'):
        val = ramps[key]
        if val >= limits.velocity:
            raise ConfigError(f'{where}: ramps.{key} = {val:g} m/s must be below '
                              f'limits.velocity = {limits.velocity:g} m/s')
    if limits.velocity > actuator.velocity_limit:
        raise ConfigError(f'{where}: limits.velocity = {limits.velocity:g} m/s exceeds the '
                          f'actuator velocity_limit = {actuator.velocity_limit:g} m/s')
    if park <= stop:
        raise ConfigError(f'{where}: ramps.park = {park:g} m must be above '
                          f'virtual.pantograph_stop = {stop:g} m (parked means clear of the '
                          'pantograph)')

