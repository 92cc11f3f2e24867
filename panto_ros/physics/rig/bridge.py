"""The rig bridge's logic, shared by the ``rig_bridge`` node and the batch loop.

:class:`BridgeCore` holds the force estimate, the compensator, the envelope and the
phase of the bridge; the node only moves messages in and out of it, so the node and
:mod:`.loop` make exactly the same calls in the same order (a lockstep run of the
nodes equals the batch run).

Phases and what the actuator is commanded in each (one command per hardware sample,
except ``running``, where one command answers each wire state):

- ``unconfigured``: nothing (no command is sent);
- ``taring``: hold at park; the load-cell readings are averaged into the tare;
- ``inactive``: hold at park (configured, not active);
- ``approach``: rate-limited move from park to contact (``approach_velocity``);
- ``settle``: hold at contact until the contact force has stayed inside
  ``settle_band`` for ``settle_time`` (at most ten settle times); then ``ready``: the
  node starts the line under ``t0_force``, the mean force over that time, and
  :meth:`on_t0_wire` either closes the loop
  (``running``) or moves the segment onto the line's t0 wire first (``approach``
  again, ``repositioned``; when that settles, ``ready`` closes the loop at once);
- ``running``: the compensated wire trajectory (:class:`.compensation.Compensator`);
- ``ramp_out``: from the present position back to park; then ``inactive``;
- ``tripped``: hold ``hold_time``, then to park at ``park_velocity``; stays tripped.

With ``frf`` (a :class:`.pantograph_id.SinePlan`, the ``frf`` task of rig_bridge) the
loop never closes: the approach goes to ``frf.z0``, and once settled the phase is
``frf``: the stepped sine of :class:`.pantograph_id.SteppedSine` (one command per
hardware sample) on this core's force estimate, envelope (contact checks included)
and slew limits; when it is done (:attr:`frf_result`) the segment ramps out to park.
A stop of the test (the force leaving the band of sure contact) trips ``frf_stopped``.

Every command passes the slew limits of :class:`.supervision.CommandShaper`; the
measured segment is checked against the commands (``not_following``), the load cell
on the approach (``load_cell_implausible``), and a park counts only once the measured
state confirms it (:class:`.supervision.ParkCheck`); then the load cell is read again
at park for its drift. With ``clocked`` (a realtime bridge) the moves run on the
caller's clock (``now``) rather than one step per command.
"""

from __future__ import annotations

from collections import deque
import dataclasses
import math

from panto_ros.physics.rig.compensation import (
    Compensator,
    ForceEstimator,
    LinePredictor,
    PantographPredictor,
)
from panto_ros.physics.rig.config import RigConfig
from panto_ros.physics.rig.envelope import Envelope, Move, Trip
from panto_ros.physics.rig.supervision import (
    ApproachCheck,
    CommandShaper,
    FollowMonitor,
    ParkCheck,
    offset_drift,
)
from panto_ros.physics.rig.watch import LAG_MAX, ActuatorWatch, CommandLatency, PantographWatch

#: m, a t0 wire this far from the segment is reached by a move before the loop closes
REPOSITION_TOLERANCE = 2e-4
#: Commands (one second at 1 kHz) over which the echo's median latency is taken before
#: the compensation may count on another command lag (``adapt_lag``).
LAG_BLOCK = 1000

PHASES = ('unconfigured', 'taring', 'inactive', 'approach', 'settle', 'ready', 'running',
          'frf', 'ramp_out', 'tripped')


class BridgeCore:
    """Force estimate, compensation, envelope and ramps of one rig."""

    def __init__(self, rig: RigConfig, dt: float, *, predictor: str | None = None,
                 catenary=None, speed: float = 0.0, x0: float = 0.0,
                 contact_target: float = 0.0, command_lag: int = 0,
                 speed_ramp: float | None = None, pantograph=None, contact=None,
                 clocked: bool = False, frf=None, adapt_lag: bool = False):
        self.rig = rig
        self.frf = frf  # the stepped sine's plan (the frf task), or None: the loop
        self.sine = None  # the stepped sine running (phase frf)
        self.frf_result = None  # its FrfMeasurement, once done
        if frf is not None:
            frf.check(rig)
            contact_target = frf.z0
        self.clocked = bool(clocked)
        self.clock: float | None = None  # the caller's clock (s), set before each call
        # The rig's time now as the caller estimates it (s; a clocked bridge's), set
        # before each call: it dates the commands sent late.
        self.rig_now: float | None = None
        self._command_at = -float('inf')  # the newest command's date (s)
        self._watch_at = -float('inf')  # the newest command's date for the watch (s)
        self.dt = float(dt)
        self.estimator = ForceEstimator(rig, dt)
        kind = predictor or rig.predictor
        self.line, self.pantograph = self._predictors(kind, catenary, speed, x0, speed_ramp,
                                                      pantograph, contact)
        line, panto = self.line, self.pantograph
        self.compensator = Compensator(rig, dt, kind, line, panto)
        # The models checked against the measurement while the loop runs (watch.py).
        self.actuator_watch = ActuatorWatch(rig.actuator, dt)
        self.pantograph_watch = PantographWatch(dt) if panto is not None else None
        self._closed_at = None  # stamp of the sample the loop closed at (s)
        # Samples between the sample a command answers and the period it acts in: 0 in
        # lockstep; 1 in realtime, where the answer reaches the rig after its next tick
        # has begun (the loop through the catenary takes about a millisecond).
        self.command_lag = int(command_lag)
        # The rig's echo of the command it applied (common.py: the joint
        # '<joint>/command' in rig/actuator/state): seen at all (``echo_seen``), and the
        # watch's timing while the loop runs (``echo``, fixed when it closes).
        self.echo_seen = False
        self.echo = False
        # ``adapt_lag``: count on the lag the echo measures (_adapt_lag).
        self.command_latency = CommandLatency(dt, self.command_lag, adapting=adapt_lag)
        self.compensator.horizon += self.command_lag * self.dt
        if rig.actuator.command_interface == 'position_velocity':
            # An interpolated command reaches its point a period after it is sent: half a
            # period later than a held one, whose mean the horizon counts.
            self.compensator.horizon += 0.5 * self.dt
        self.envelope = Envelope(rig.limits)
        self.shaper = CommandShaper(rig.limits.velocity, rig.limits.acceleration, dt)
        self.shaper.reset(rig.park)
        self.follow = FollowMonitor(rig, dt)
        self.approach_check = ApproachCheck(rig)
        self.park_check = ParkCheck(rig)
        self.refusal: str | None = None  # why the loop was not closed (load cell)
        self.follow_fault: str | None = None  # not following while already tripped
        self.drift_readings: list[float] | None = None
        self.offset_drift: float | None = None  # N, load cell at park minus the tare
        self._state_t = None  # stamp of the newest state the checks took
        self._readings_done = False  # the tare is taken
        self.ending = False  # ramping out or tripped: the park is to be confirmed
        self.contact_target = float(contact_target)
        self.phase = 'unconfigured'
        self.trip: Trip | None = None
        self.command = rig.park
        # m/s, the newest command's velocity (rig/actuator/command data[1], the shaped
        # command's rate) for an actuator that takes position and velocity; else None.
        self.command_velocity = 0.0 \
            if rig.actuator.command_interface == 'position_velocity' else None
        self.force = 0.0
        self.move: Move | None = None
        self._readings: list[float] = []
        self._settle = 0
        self._settle_window: deque = deque()
        self.repositioned = False  # the segment moved onto the line's t0 wire
        self.t0_wire = None
        self.t0_force = 0.0  # mean contact force over the settle time: the line's t0 force
        self.last = None  # newest (t, reading, z, v, a)
        self.segment = None  # newest measured segment (t of its state, z, v), out of taring
        self._prev_state = None

    def _predictors(self, kind, catenary, speed, x0, speed_ramp, pantograph, contact):
        """Return the shadow line and the pantograph model the predictor ``kind`` needs."""
        rig, dt = self.rig, self.dt
        line = panto = None
        if kind in ('line', 'model'):
            if catenary is None:
                raise ValueError(f'predictor {kind!r} needs the catenary model')
            # The shadow line moves the train as the catenary node does (speed_ramp_m).
            ramp = rig.speed_ramp if speed_ramp is None else speed_ramp
            line = LinePredictor(catenary, speed, dt, x0, rig.force_trend, ramp)
        if kind == 'model':
            if pantograph is None:
                raise ValueError("predictor 'model' needs the pantograph model")
            from panto_ros.physics.contact import PenaltyContact
            panto = PantographPredictor(pantograph, contact or PenaltyContact(), dt,
                                        self.estimator.model, pin_head=rig.head_from_force)
        return line, panto

    # --- transitions (the lifecycle node calls these) -----------------------------------
    def configure(self, z_now: float | None = None) -> None:
        """Start taring at park (from ``z_now``, the measured segment, if known)."""
        self.phase = 'taring'
        self._readings = []
        self.trip = None
        self.envelope.reset()
        self.park_check.reset()
        self.follow.started = False
        self.drift_readings = None
        self.offset_drift = None
        self.refusal = None
        self.follow_fault = None
        self._state_t = None
        self._readings_done = False
        self.ending = False
        if z_now is not None and abs(z_now - self.rig.park) > self.rig.limits.park_tolerance:
            # Not at park: get there within the slew limits before the tare.
            self.shaper.reset(z_now)
            self.move = Move(z_now, self.rig.park, self.rig.approach_velocity, self.dt)
            self.command = float(z_now)
        else:
            self.shaper.reset(self.rig.park)
            self.command = self.rig.park

    def activate(self, z_now: float) -> None:
        """Ramp in: from the present segment height to the contact target."""
        self.repositioned = False
        self.t0_wire = None
        self.move = Move(z_now, self.contact_target, self.rig.approach_velocity, self.dt)
        self.phase = 'approach'
        self.envelope.reset()
        self.approach_check.reset()
        self.park_check.reset()

    def place(self, z: float) -> None:
        """Take the segment as put at ``z`` at rest (a batch loop's reset, not a command)."""
        self.shaper.reset(z)
        self.follow.started = False
        self.command = float(z)
        self._command_at = self._watch_at = -float('inf')

    def on_t0_wire(self, z: float, v: float) -> bool:
        """Take the line's wire at t0; return whether the loop closes now.

        The line settles under the t0 force, so its wire at t0 is not where the segment
        waits (the nominal height). If it is further than REPOSITION_TOLERANCE, the
        segment first moves there at the approach velocity and settles again
        (``repositioned``); the loop then closes against that same t0 wire, without a
        second handshake (the catenary answers a repeated t0 with the same state).
        The line was started under the force at the nominal height and the panhead now
        presses with the force at the line's height: the same small mismatch as the
        handshake of simulation.py, where the pantograph settles on the wire its t0
        force produced.
        """
        self.t0_wire = (float(z), float(v))
        if abs(z - self.command) <= REPOSITION_TOLERANCE:
            self.close_loop()
            return True
        self.repositioned = True
        self.contact_target = float(z)
        self.move = Move(self.command, float(z), self.rig.approach_velocity, self.dt)
        self.phase = 'approach'
        return False

    def close_loop(self) -> None:
        """Close the loop (the line started under the t0 force): follow the wire from now on."""
        self.compensator.reset()
        self.actuator_watch.reset()
        self.command_latency.reset()
        self.echo = self.echo_seen
        self._closed_at = self.segment[0] if self.segment is not None else None
        if self.pantograph_watch is not None:
            self.pantograph_watch.reset()
        if self.pantograph is not None:
            # The pantograph model settles on the segment as the newest sample has it,
            # so the first command already predicts from the present force.
            self.pantograph.reset()
            if self.segment is not None:
                self.pantograph.observe(*self.segment, self.force)
        self.phase = 'running'

    def watch_report(self) -> dict:
        """Return the watched models' figures and why they degrade the run (watch.py)."""
        from panto_ros.physics.rig.watch import report
        now = self.segment[0] if self.segment is not None else None
        out = report(self.actuator_watch, self.pantograph_watch, self._closed_at, now,
                     latency=self.command_latency if self.echo else None,
                     sends_timed=self.clocked and not self.echo)
        if self.command_velocity is not None:
            out['actuator']['not_watched'] = (
                'position-velocity commands: the watch models held commands, not the '
                "actuator's ramping reference; identify the actuator (panto rig identify)")
        return out

    def deactivate(self, z_now: float) -> None:
        """Ramp out to park."""
        self.move = Move(z_now, self.rig.park, self.rig.approach_velocity, self.dt)
        self.phase = 'ramp_out'
        self.park_check.reset()
        self.ending = True

    def trip_now(self, trip: Trip, z_now: float) -> None:
        """Latch a trip: hold, then park within the velocity limit."""
        if self.phase == 'tripped':
            return
        # What the bridge was doing: a trip's reason names the limit, this names the state.
        self.trip = dataclasses.replace(trip, context={
            'phase': self.phase, 'command_m': self.shaper.u,
            'command_rate_m_s': self.shaper.rate, 'force_n': self.force,
            'segment_m': None if self.segment is None else self.segment[1],
            'follow_error_m': self.follow.error if self.follow.started else None})
        self.phase = 'tripped'
        self.park_check.reset()
        self.ending = True
        # From the shaped command: the hold keeps what the hardware was last sent.
        self.move = Move(self.shaper.u, self.rig.park, self.rig.park_velocity, self.dt,
                         hold=self.rig.hold_time)

    def observe_state(self, t: float, z: float, v: float, now: float | None = None,
                      sampled_at: float | None = None) -> None:
        """Check one measured actuator state (stamp ``t``) against the commands sent.

        ``now`` and ``sampled_at`` are the caller's clock (the bridge's): when the state
        arrived and when the rig sampled it; they date the park confirmation.
        """
        if self._state_t is not None and t <= self._state_t:
            return
        self._state_t = t
        if self.phase in ('unconfigured',) or not (abs(z) < 1e9 and abs(v) < 1e9):
            return
        when = t if now is None else now
        self.park_check.observe(z, v, when, when if sampled_at is None else sampled_at)
        if not self.follow.started:
            self.follow.start(t, z, v)
            return
        hit = self.follow.check(t, z)
        if hit is None:
            return
        err, lasted = hit
        text = (f"the segment is {err * 1e3:+.1f} mm off the actuator model's response to "
                f'the commands sent for {lasted * 1e3:.0f} ms (limit '
                f'{self.rig.limits.follow_error * 1e3:g} mm for '
                f'{self.rig.limits.follow_time * 1e3:g} ms): the actuator does not follow')
        if self.phase == 'tripped':
            if self.follow_fault is None:
                self.follow_fault = text
            return
        self.trip_now(Trip('not_following', text, t, err, self.rig.limits.follow_error),
                      self.command)

    def supervise(self, now: float) -> None:
        """Judge the park confirmation on the caller's clock."""
        if self.ending and self.phase in ('tripped', 'inactive') and self.parked:
            self.park_check.asked(now)
        self.park_check.overdue(now)

    @property
    def parked_measured(self) -> bool:
        """Whether the measured state confirmed the park."""
        return self.park_check.confirmed is not None

    @property
    def park_failed(self) -> bool:
        """Whether the park was not confirmed in time: the actuator position is unknown."""
        return self.park_check.failed

    @property
    def drift_done(self) -> bool:
        """Whether the load cell has been read again at park (or has no tare to drift from)."""
        return self.offset_drift is not None or not self._readings_done

    # --- per sample ---------------------------------------------------------------------
    def on_sample(self, t: float, reading: float, z: float, v: float,
                  a: float | None = None, ages: dict | None = None,
                  t_state: float | None = None, now: float | None = None) -> float:
        """Feed one hardware sample; return the contact-force estimate (N).

        Checks the envelope (a violation trips) and advances the taring and settling.
        ``t_state`` is the actuator state's own stamp when it is not the reading's (a
        realtime bridge pairs the newest of each): the rates between two states use it.
        ``now``: the caller's clock when the sample arrived (dates the park confirmation).
        """
        ts = t if t_state is None else t_state
        self.last = (t, reading, z, v, a)
        self.observe_state(ts, z, v, now, now)
        self._read_drift(reading)
        if self.phase == 'taring':
            return self._tare_sample(t, reading, ts, z, v, a)
        f = self.estimator.force(reading, t, z, v, a)
        self.force = f
        self.segment = (ts, z, v)
        if self.phase == 'running':
            self._watch_sample(ts, z, v, f)
        if self.phase in ('unconfigured',):
            return f
        extra = {'load-cell reading': reading}
        a_env, dz_dt = (0.0 if a is None else a), None
        prev = self._prev_state
        if prev is not None and ts > prev[0]:
            step = ts - prev[0]
            dz_dt = (z - prev[1]) / step
            if a is None:
                a_env = (v - prev[2]) / step
        if prev is None or ts > prev[0]:
            self._prev_state = (ts, z, v)
        trip = self.envelope.check(t, z=z, v=v, a=a_env, force=f, ages=ages,
                                   contact_checks=self.phase in ('running', 'frf'),
                                   extra=extra, dz_dt=dz_dt)
        if trip is not None and self.phase != 'tripped':
            self.trip_now(trip, self.command)
        if self.phase == 'frf':
            self._frf_sample(t, z, f)
            return f
        if self.phase in ('approach', 'settle'):
            why = self.approach_check.sample(
                z, f, record=self.phase == 'approach' and not self.repositioned)
            if why is not None:
                self._refuse_loop(why, t, f)
                return f
        if self.phase == 'settle':
            self._settle += 1
            win = self._settle_window
            win.append(f)
            n = max(1, int(round(self.rig.settle_time / self.dt)))
            if len(win) > n:
                win.popleft()
            # Settled: the settle time has passed and the force over its last stretch
            # stays inside the band (the panhead rings after the move for a second or
            # more: its damping is light); give up waiting after ten settle times.
            if self._settle >= n and (max(win) - min(win) <= self.rig.settle_band
                                      or self._settle >= 10 * n):
                self.t0_force = sum(win) / len(win)
                why = self.approach_check.judge(self.t0_force)
                if why is not None:
                    self._refuse_loop(why, t, self.t0_force)
                    return f
                self.phase = 'ready'
                if self.frf is not None:
                    self._start_frf(t, z, f)
        return f

    def _read_drift(self, reading: float) -> None:
        if self.ending and self.park_check.confirmed is not None \
                and self.offset_drift is None and self._readings_done:
            # Parked, measured: read the load cell again for its drift since the tare.
            if self.drift_readings is None:
                self.drift_readings = []
            self.drift_readings.append(reading)
            if len(self.drift_readings) >= self.rig.tare_samples:
                self.offset_drift = offset_drift(self.drift_readings, self.estimator.tare)

    def _tare_sample(self, t: float, reading: float, ts: float, z: float, v: float,
                     a: float | None) -> float:
        """Take a reading toward the tare at park (phase taring); the force is 0 then."""
        self._prev_state = (ts, z, v)
        if self.move is not None and not self.move.done:
            return 0.0  # still moving to park: no tare yet
        self._readings.append(reading)
        if len(self._readings) >= self.rig.tare_samples:
            self.estimator.set_tare(self._readings)
            self._readings_done = True
            self.phase = 'inactive'
        self.estimator.acceleration(t, z, v, a)
        self.force = 0.0
        return self.force

    def _watch_sample(self, ts: float, z: float, v: float, f: float) -> None:
        """Feed the model watch the measured segment and force (the loop closed)."""
        if not self.echo:
            self.actuator_watch.sample(ts, z)
        if self.pantograph is not None:
            self.pantograph.observe(ts, z, v, f)
            if self.pantograph.horizon_error is not None:
                # Its prediction over the horizon against the force measured then:
                # the error the compensation acts on (a pinned observer's own error
                # is nought by construction).
                self.pantograph_watch.sample(self.pantograph.horizon_error, f)

    def _start_frf(self, t: float, z: float, f: float) -> None:
        """Settled at ``frf.z0``: start the stepped sine from this sample, at rest."""
        from panto_ros.physics.rig.pantograph_id import SteppedSine
        self.sine = SteppedSine(self.rig, self.frf, self.dt, self.estimator.tare,
                                own_checks=False)
        self.phase = 'frf'
        self._frf_sample(t, z, f)

    def _frf_sample(self, t: float, z: float, f: float) -> None:
        """Hand the stepped sine one sample; a stop trips, the end ramps out to park."""
        from panto_ros.physics.rig.pantograph_id import FrfAborted
        try:
            self.sine.take(t, z, f)
        except FrfAborted as exc:
            self.trip_now(Trip('frf_stopped', f'the stepped sine stopped: {exc}', t, f),
                          self.command)
            return
        if self.sine.done:
            self.frf_result = self.sine.measurement({'tare_n': self.estimator.tare,
                                                     't0_force_n': self.t0_force})
            self.deactivate(self.command)

    def _refuse_loop(self, why: str, t: float, force: float) -> None:
        self.refusal = why
        self.trip_now(Trip('load_cell_implausible', why, t, force), self.command)

    def _commanded(self, u: float) -> float:
        u = self.shaper(u, self.clock if self.clocked else None)
        self.command = u
        t = self.last[0] if self.last else 0.0
        at = t + self.command_lag * self.dt
        if self.clocked and self.rig_now is not None and self.phase != 'running':
            # A command sent late (this bridge stalled, or the rig's samples stopped and
            # the timer carries the move on) acts at the rig from when it is sent, not
            # one period after the sample it answers: dated early, the actuator models
            # would run ahead of the segment, and the follow check blamed the actuator
            # (a 130 ms stall on the approach read as +5.6 mm, not_following). Not in
            # the loop, whose commands answer each sample within its period and whose
            # prediction horizon counts on that dating (the estimate's jitter would
            # reach the inertia correction and the predicted force).
            at = max(at, self.rig_now)
        self._command_at = at = max(at, self._command_at)
        vel = None if self.command_velocity is None else self.shaper.rate
        self.command_velocity = vel
        self.estimator.commanded(at, u, vel)
        self.follow.command(at, u, vel)
        if self.phase == 'running':
            self.command_latency.sent(t, u)
        if self.phase == 'running' and vel is None and not self.echo:
            # The watch's model holds each command (watch.py); a position-velocity
            # reference ramps between them, which it does not model (see watch_report).
            if self.clocked and self.rig_now is not None:
                # The rig takes a command at its first tick after it arrived. One sent
                # later than the period after its sample (this bridge stalled, or was
                # busy) acts later than that dating, which the compensation keeps; the
                # watch dates it at the tick after it was sent, or it reads the loop's
                # lateness as the actuator's (a realtime run with 20-74 ms stalls read
                # the exact 5 ms / 40 Hz rig as 3.5 ms / 27 Hz).
                at = max(at, math.ceil(self.rig_now / self.dt - 1e-6) * self.dt)
            self._watch_at = at = max(at, self._watch_at)
            self.actuator_watch.command(at, u)
        return u

    def echoed(self, t: float, z: float, u: float) -> None:
        """Take a state stamped ``t`` (segment ``z``) with the rig's command echo ``u``.

        ``u`` is the command the rig applied over the period this state ends (from
        ``t - dt`` on). While the loop runs on an echoing rig, the actuator watch runs
        on these commands and states (the exact timing, whatever the lateness of the
        sends) and the command latency is measured.
        """
        self.echo_seen = True
        if self.phase != 'running' or not self.echo or not math.isfinite(u):
            return
        if self._closed_at is not None and t <= self._closed_at:
            return
        if self.command_velocity is None:
            self.actuator_watch.command(t - self.dt, u)
            self.actuator_watch.sample(t, z)
        self.command_latency.echo(t, u)
        if self.command_latency.adapting:
            self._adapt_lag(t)

    def _adapt_lag(self, t: float) -> None:
        """Count on the commands' measured median lag once a block of them has acted.

        On a rig that echoes its commands, a loaded computer whose answers reach the rig
        a tick later than assumed is then compensated for it, instead of its s reading
        off by some per cent (docs/rig.md, "The lag counted on follows the echo").
        """
        lag = self.command_latency.block_median(LAG_BLOCK)
        if lag is None or lag == self.command_lag or not 0 <= lag <= LAG_MAX:
            return
        self.compensator.horizon += (lag - self.command_lag) * self.dt
        self.command_lag = lag
        self.command_latency.adopt(lag, t)

    def next_command(self, now: float | None = None) -> float | None:
        """Return the command for this sample outside ``running`` (None: send nothing).

        ``now``: the caller's clock (s), which a ``clocked`` bridge's moves run on.
        """
        if self.phase == 'taring' and self.move is not None and not self.move.done:
            self._commanded(self._advance(now))
        elif self.phase == 'frf':
            self._commanded(self.sine.command())
        elif self.phase in ('approach', 'ramp_out', 'tripped') and self.move is not None:
            self._commanded(self._advance(now))
            if self.move.done:
                if self.phase == 'approach':
                    self.phase = 'settle'
                    self._settle = 0
                    self._settle_window.clear()
                elif self.phase == 'ramp_out':
                    self.phase = 'inactive'
        elif self.phase == 'unconfigured':
            return None
        else:
            self._commanded(self.command)
        return self.command

    def _advance(self, now: float | None) -> float:
        if self.clocked and now is not None:
            return self.move.at(now)
        return self.move.next()

    @property
    def parked(self) -> bool:
        """Whether the segment is commanded at park and the move there is over.

        Commanded, not measured: :attr:`parked_measured` says whether it is there.
        """
        return abs(self.command - self.rig.park) <= 1e-12 and (self.move is None
                                                               or self.move.done)

    def sent(self, step: int, force: float) -> None:
        """Note that the node published ``force`` for line step ``step`` (0: the t0 handshake)."""
        if self.line is not None:
            if step == 0:
                self.line.start(force)
            else:
                self.line.sent(force)

    def on_wire(self, z: float, v: float, step: int | None = None,
                now: int | None = None) -> float:
        """Return the command for the wire state of line step ``step`` while running.

        ``now`` is the line step of the newest force sent (default: ``step``).
        """
        age = 0.0 if step is None or now is None else (now - step) * self.dt
        t = None if step is None else step * self.dt
        return self._commanded(self.compensator.command(z, v, t, age, step))
