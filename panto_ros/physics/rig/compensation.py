"""Actuator compensation and the contact-force estimate of the rig bridge.

Force (inertia correction): the load cell sits under the wire segment of mass m, so it
reads ``F_lc = F_c - m (a + g) + offset``. Tared at rest out of contact (``m g`` and the
offset in the tare), the contact force is ``F_c = (F_lc - tare) + m a``, where the
inertia term must carry the same first-order low-pass as the reading it corrects
(:meth:`ForceEstimator.acceleration`): unaligned, a 0.5 ms lag on a 30 N inertia term
at 20 Hz already leaves a 2 N error, and an acceleration taken from sampled velocities
aliases the actuator's within-sample acceleration (measured here: +13 % on s with an
ideal actuator), so the acceleration comes from the actuator model run from the
measured state under the commands sent.

Command (delay and dynamics compensation): the actuator reproduces its command
delayed by ``delay`` (plus half a sample for the zero-order hold) and filtered by
``w_n^2 / (s^2 + 2 zeta w_n s + w_n^2)``. The bridge therefore commands

    u = r(t + H) + (2 zeta / w_n) r'(t + H) + r''(t + H) / w_n^2

the approximate inverse of that response applied to a prediction of the wire
trajectory r over the horizon ``H = delay + dt / 2 + horizon_extra``; the second
derivative passes a first-order roll-off at ``rolloff_hz`` (the exact inverse would
amplify noise without bound). The predictors:

- ``none``: r = the wire as the catenary gives it, no inverse (uncompensated);
- ``taylor``: r(t + H) = z + v H + a H^2 / 2, with a the rolled-off difference of the
  wire velocity (the "simple" scheme of issue 9);
- ``line``: a model-based prediction of the line over the horizon. The bridge runs a
  shadow copy of the catenary model, driven by exactly the forces it sends, so it
  holds the line's full state; each sample it copies that state, advances the copy
  over the horizon under the latest force extrapolated by ``force_trend`` times its
  last increment per step (0 holds it), and reads the wire there.
  The difference between the shadow's wire and the catenary's (zero in a lockstep
  loop) is added as a correction.
- ``model``: the line prediction of ``line``, driven over the horizon by forces that a
  model of the pantograph side predicts instead of an extrapolation: a Smith
  predictor (O. J. M. Smith, "Closer control of loops with dead time", Chem. Eng.
  Prog. 53(5), 1957) with the pantograph as the plant. Over the horizon the segment
  moves only under commands already sent, so its trajectory is the actuator model's,
  started from the measured state; a pantograph model (:class:`PantographPredictor`,
  the pantograph config the bridge is given) runs against the measured segment each
  sample and, copied, against that predicted trajectory over the horizon. Its forces,
  plus the present difference between the measured force and the model's (the
  model's error, held over the horizon), drive the shadow line. With ``line`` the
  loop is stable only where a tuned ``force_trend`` happens to fit (the modal window at
  250 km/h); ``model`` needs no tuning but a pantograph model (identified, or the
  config of the pantograph on the rig).
"""

from __future__ import annotations

import collections
import math

import numpy as np

from panto_ros.physics.params import ConfigError
from panto_ros.physics.rig.config import RigConfig

#: Gain of the pinned observer on the panhead velocity the measured force implies (its
#: change per sample over the contact stiffness): 0.3 measured best of 0, 0.3 and 1 on
#: the issue's combined case (s +9.0, +0.6, +0.7 %; 1 costs the exact model max +1 %).
PIN_VELOCITY = 0.3


class ForceEstimator:
    """Tare, inertia correction and filter alignment of the load-cell reading."""

    def __init__(self, rig: RigConfig, dt: float, substeps: int = 4):
        from panto_ros.physics.rig.actuator import Actuator
        self.mass = rig.segment_mass
        self.dt = float(dt)
        self.substeps = int(substeps)
        h = self.dt / self.substeps
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * rig.load_cell.cutoff_hz * self.dt)
        self.alpha_h = 1.0 - math.exp(-2.0 * math.pi * rig.load_cell.cutoff_hz * h)
        self.model = Actuator(rig.actuator, h, period=self.dt)
        # The accelerometer already passed the cell's own low-pass before it was sampled.
        self.accel_conditioned = rig.accelerometer_filter == 'load_cell'
        self.interpolated = rig.actuator.command_interface == 'position_velocity'

        self.tare = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the state and the filter (before a new run)."""
        self._prev = None  # (t, z, v) of the previous sample
        self.a_filtered = 0.0
        self._a_prev = None  # the previous measured acceleration
        self._pending: list[tuple[float, float]] = []

    def set_tare(self, readings) -> float:
        """Tare from load-cell readings taken at rest out of contact; return it."""
        values = [float(r) for r in readings]
        if not values:
            raise ValueError('no load-cell readings to tare with')
        self.tare = sum(values) / len(values)
        return self.tare

    def commanded(self, t: float, u: float, velocity: float | None = None) -> None:
        """Record the command ``u`` (and its ``velocity``) sent after the sample at ``t``."""
        if self._prev is None:
            self._pending.append((float(t), float(u), velocity))
        else:
            self.model.command(t, u, velocity)

    def acceleration(self, t: float, z: float, v: float,
                     a_measured: float | None = None) -> float:
        """Return the segment acceleration as the load cell's low-pass sees it (m/s^2).

        Measured: the accelerometer's reading as it is when the rig conditions it
        through the cell's own low-pass before sampling (``accelerometer_filter:
        load_cell``); otherwise its samples through that low-pass here, which cannot
        recover what the sampling missed (on a 400 Hz actuator the acceleration lives
        at 300-500 Hz, near the 1 kHz sampling's Nyquist). Estimated:
        the actuator model (:class:`.actuator.Actuator`, the identified delay and
        dynamics) is started from the previous sample's measured state and driven
        over the period by the commands the bridge sent; its acceleration passes the
        cell's low-pass at the sub-step. A held command makes the actuator's
        acceleration jump at every sample, so the acceleration within a period is
        not what the sampled states show: an estimate from sampled velocities alone
        (a difference, or a low-pass of a linear velocity) reads that saw-tooth at
        the sample instant as a force in phase with the segment velocity, a spurious
        damper in the loop (measured here: +13 % on s with an ideal actuator).
        """
        if a_measured is not None and self.accel_conditioned:
            # The same band as the reading, sampled at the same instant: nothing to align.
            self.a_filtered = float(a_measured)
            self._prev = (float(t), float(z), float(v))
            return self.a_filtered
        if a_measured is not None:
            self._filter_measured(float(a_measured))
            self._prev = (float(t), float(z), float(v))
            return self.a_filtered
        m = self.model
        if self._prev is None:
            m.reset(float(z), float(t))
            for tc, u, vc in self._pending:
                m.command(tc, u, vc)
            self._pending = []
        else:
            t0, z0, v0 = self._prev
            m.t, m.z, m.v = t0, z0, v0
            acc = []
            for _ in range(self.substeps):
                m.substep()
                acc.append(m.a)
            # The measured velocity change fixes the mean acceleration over the period;
            # the model gives its shape. With the model exact (lockstep virtual rig) the
            # correction is zero; with the command's arrival off by some latency
            # (realtime) it removes most of the error.
            span = float(t) - t0
            corr = ((float(v) - v0) - (m.v - v0)) / span if span > 0 else 0.0
            for a in acc:
                self.a_filtered += self.alpha_h * (a + corr - self.a_filtered)
        self._prev = (float(t), float(z), float(v))
        return self.a_filtered

    def _filter_measured(self, a: float) -> None:
        # Interpolated commands: the accelerometer's samples, taken linear in between,
        # through the cell's low-pass at the sub-step as the cell filters the force (a
        # once-per-sample update lags 0.2 ms where a 300 Hz cell lags 0.5 ms; on the
        # 5 ms / 40 Hz rig: truth max +0.07 % against +1.03 %). Held commands make the
        # acceleration jump at each sample, so joined samples are not its shape there:
        # the once-per-sample update stays (joined, a 1 ms / 60 Hz loop rang at 6 N).
        prev = self._a_prev
        self._a_prev = a
        if prev is None or not self.interpolated:
            self.a_filtered += self.alpha * (a - self.a_filtered)
            return
        n = self.substeps
        for j in range(1, n + 1):
            self.a_filtered += self.alpha_h * (prev + (a - prev) * j / n - self.a_filtered)

    def force(self, reading: float, t: float, z: float, v: float,
              a_measured: float | None = None) -> float:
        """Contact force (N) from one load-cell reading and the segment state."""
        a = self.acceleration(t, z, v, a_measured)
        return (reading - self.tare) + self.mass * a


class Compensator:
    """Wire trajectory -> actuator command (prediction over the horizon + inverse)."""

    def __init__(self, rig: RigConfig, dt: float, predictor: str | None = None,
                 line_predictor=None, pantograph_predictor=None):
        self.rig = rig
        self.dt = float(dt)
        act = rig.actuator
        self.omega = act.omega
        self.zeta = act.damping
        self.kind = predictor or rig.predictor
        if self.kind in ('line', 'model') and line_predictor is None:
            raise ValueError(f'the {self.kind} predictor needs a shadow line (LinePredictor)')
        if self.kind == 'model' and pantograph_predictor is None:
            raise ValueError('the model predictor needs a pantograph model '
                             '(PantographPredictor)')
        self.line = line_predictor
        self.pantograph = pantograph_predictor
        self.horizon = act.delay + 0.5 * self.dt + rig.horizon_extra
        self.beta = 1.0 - math.exp(-2.0 * math.pi * rig.rolloff_hz * self.dt)
        self.reset()

    def reset(self) -> None:
        """Forget the history (before a new run)."""
        self._v_prev = None
        self._t_prev = None
        self.a_wire = 0.0
        self._ap = 0.0

    def command(self, z: float, v: float, t: float | None = None, age: float = 0.0,
                step: int | None = None) -> float:
        """Actuator command (m) for the wire state (z, v) at time ``t`` (line step ``step``).

        ``age`` (s) is how much older the wire state is than the newest force sent (zero
        in lockstep; in realtime the catenary's answer may lag a sample or two): the
        prediction reaches that much further.
        """
        if self.kind == 'none':
            return float(z)
        H = self.horizon
        if self._v_prev is not None:
            step_t = self.dt if t is None or self._t_prev is None else t - self._t_prev
            if step_t > 0:
                self.a_wire += self.beta * ((v - self._v_prev) / step_t - self.a_wire)
        self._v_prev = v
        self._t_prev = t
        if self.kind == 'taylor':
            a = self.a_wire
            H += age
            zp, vp, ap = z + v * H + 0.5 * a * H * H, v + a * H, a
        elif self.kind == 'model':
            steps = max(1, int(math.ceil(H / self.dt - 1e-9))) + 1
            forces = self.pantograph.forces(steps)
            zp, vp, ap = self.line.predict(H, z, v, step, forces)
        else:
            zp, vp, ap = self.line.predict(H, z, v, step)
        self._ap += self.beta * (ap - self._ap)
        w = self.omega
        return zp + (2.0 * self.zeta / w) * vp + self._ap / (w * w)


def check_shadow_line(model: type, name: str = '') -> None:
    """Refuse a catenary model the ``line`` and ``model`` predictors cannot step ahead.

    They step a shadow copy of the line over the horizon and restore it from a shallow
    copy of its attributes: a snapshot only for a model whose ``SHALLOW_SNAPSHOT`` says
    it reassigns its state at each step. Raises ConfigError saying why.
    """
    if not getattr(model, 'SHALLOW_SNAPSHOT', False):
        raise ConfigError(
            "the 'line' and 'model' predictors need a shadow line they can predict on and "
            f'restore: {model.__name__} {name!r} updates its state in place, so its '
            "predictions would corrupt the shadow's state (a lockstep rig run on the FE line "
            'read s 263 N and max 1489 N). Run the rig on the simple line or on '
            "en50318_modal_window, the FE line's real-time reduction")


class LinePredictor:
    """Shadow copy of the catenary, advanced by the forces the bridge sends.

    The catenary model must keep its state in attributes it reassigns (never mutates
    in place) at each step, so a shallow copy of ``vars()`` is a snapshot: true of the
    ``simple`` and ``modal_window`` models (tested against a full run). A model with
    compiled steps (the modal window's ``prepare_steps``, ``steps_ahead`` and
    ``step_compiled``: 7 us a step where Python takes 70) takes them, for the shadow's
    own step and the horizon; the results agree to round-off (issue 22, part 5).
    """

    def __init__(self, catenary, speed: float, dt: float, x0: float = 0.0,
                 force_trend: float = 0.0, ramp: float = 0.0):
        from panto_ros.physics.simulation import CatenarySide
        check_shadow_line(type(catenary), getattr(catenary, 'name', ''))
        self.side = CatenarySide(catenary, speed, dt, x0, ramp=ramp)
        self.dt = float(dt)
        if getattr(catenary, 'prepare_steps', None) is not None:
            # The line's compiled steps (the modal window's), ready now, not in the loop.
            catenary.prepare_steps(self.dt)
        self.trend = float(force_trend)
        self.force = 0.0
        self.slope = 0.0
        self.started = False
        self.history: dict[int, tuple[float, float]] = {}

    def start(self, static_force: float) -> tuple[float, float]:
        """Settle under the t0 force the bridge sent; return the shadow's wire."""
        self.force = float(static_force)
        self.slope = 0.0
        self.started = True
        self.history = {0: self.side.start(static_force)}
        return self.history[0]

    def sent(self, force: float) -> tuple[float, float]:
        """Advance the shadow line by one step under ``force``, the force the bridge sent."""
        self.slope = float(force) - self.force
        self.force = float(force)
        side = self.side
        step = getattr(side.catenary, 'step_compiled', None)
        if step is not None and step(self.dt, side.position_at(side.n + 1), force):
            side.n += 1   # CatenarySide.advance, through the line's compiled step
            out = side.catenary.wire()
        else:
            out = side.advance(force)
        self.history[self.side.n] = out
        self.history.pop(self.side.n - 64, None)
        return out

    def predict(self, horizon: float, z: float, v: float,
                step: int | None = None, forces=None) -> tuple[float, float, float]:
        """Return the wire height, velocity, acceleration ``horizon`` s past the shadow's now.

        (z, v) is the catenary's wire at line step ``step`` (default: the shadow's
        present step); the shadow's own wire at that step gives the correction.
        ``forces`` (one per step over the horizon and one more) replaces the
        extrapolated force (the ``model`` predictor).
        """
        side = self.side
        cat = side.catenary
        z0, v0 = self.history.get(side.n if step is None else step, cat.wire())
        n0 = side.n
        steps = max(1, int(math.ceil(horizon / self.dt - 1e-9)))
        xs, fs = [], []
        end = cat.length - self.dt * side.speed - 1e-9
        x = side.position_at(n0)
        # One step past the horizon for the acceleration there.
        for k in range(steps + 1):
            if x >= end:
                break
            fk = forces[min(k, len(forces) - 1)] if forces is not None else \
                self.force + self.trend * (k + 1) * self.slope
            x = side.position_at(n0 + k + 1)
            xs.append(x)
            fs.append(max(fk, 0.0))
        ahead = getattr(cat, 'steps_ahead', None)
        fast = ahead(self.dt, xs, fs) if ahead is not None else None
        if fast is not None:
            # The line's compiled steps on a copy of its state (the modal window).
            zs, vs = [z0, *fast[0].tolist()], [v0, *fast[1].tolist()]
        else:
            zs, vs = [z0], [v0]
            saved = dict(vars(cat))
            for fk in fs:
                zk, vk = side.advance(fk)
                zs.append(zk)
                vs.append(vk)
            vars(cat).clear()
            vars(cat).update(saved)
            side.n = n0
        k = min(int(horizon / self.dt), len(zs) - 2) if len(zs) > 1 else 0
        if len(zs) < 2:
            return z, v, 0.0
        frac = min(max(horizon / self.dt - k, 0.0), 1.0)
        zp = zs[k] + frac * (zs[k + 1] - zs[k])
        vp = vs[k] + frac * (vs[k + 1] - vs[k])
        j = min(k + 1, len(vs) - 1)
        ap = (vs[j] - vs[j - 1]) / self.dt if j >= 1 else 0.0
        return zp + (z - z0), vp + (v - v0), ap


class PantographPredictor:
    """The pantograph side of the Smith predictor: a model of the pantograph on the rig.

    Each sample it advances one period against the measured segment (an open-loop
    observer of the panhead: the model is passive and damped, so its state follows
    the real one as far as the model is right) and notes its error, the measured
    contact force minus its own. With ``pin_head`` (the rig config's
    ``compensation.head_from_force``) the observer is closed on the measured force: the
    model's panhead is put where that force says the real one is. Measured on the
    simple line (5 ms / 40 Hz, 250 km/h): open-loop, a real panhead 10 % heavier than
    the model makes the loop oscillate at 24 Hz and trip (the held error misses the
    inertia of the mass the model lacks, and the model's head drifts from the real
    one); pinned, head masses from 0.7 to 1.3 times the model's keep s within 0.4 %
    (docs/rig.md, "A pantograph that is not its model").

    :meth:`forces` then predicts the contact force over the horizon: the actuator
    model, started from the measured segment state, moves under the commands already
    sent, and a copy of the pantograph model follows that segment; the error is added,
    held.
    """

    def __init__(self, pantograph, contact, dt: float, actuator, substeps: int = 4,
                 pin_head: bool = False):
        from panto_ros.physics.pantograph.lumped import LumpedPantograph
        from panto_ros.physics.simulation import PantographSide
        if pin_head and not isinstance(pantograph, LumpedPantograph):
            raise ValueError('compensation.head_from_force needs a lumped pantograph model '
                             f'(masses, springs and dampers), got {type(pantograph).__name__} '
                             f'{getattr(pantograph, "name", "")!r}')
        self.pin_head = bool(pin_head)
        self._head = None
        self.side = PantographSide(pantograph, contact, dt, substeps)
        self.dt = float(dt)
        self.actuator = actuator  # the estimator's actuator model (its command history)
        self.now = None  # measured segment (t, z, v) at the newest sample
        self.error = 0.0
        #: N, the measured force minus what :meth:`forces` predicted for this sample one
        #: horizon ago (None until a prediction comes due): the model's error as the
        #: compensation sees it (the observer's own ``error`` is nought once pinned).
        self.horizon_error = None
        self._due = collections.deque()  # (t, predicted force) of the horizon's end
        # The horizon in one compiled loop (rig/kernels.py) for a lumped model on its
        # exact update; compiled (or loaded from numba's cache) here, not in the loop.
        from panto_ros.physics.integrate import LinearStepper
        from panto_ros.physics.rig import kernels
        self._kernel = (isinstance(pantograph, LumpedPantograph)
                        and type(self.side.stepper) is LinearStepper and kernels.warm_up())

    def reset(self) -> None:
        """Forget the observer (it settles again at the next sample)."""
        self.now = None
        self.error = 0.0
        self.horizon_error = None
        self._due.clear()
        self._head = None

    def observe(self, t: float, z: float, v: float, force: float) -> None:
        """Take one sample: measured segment (z, v) at ``t`` and contact force (N)."""
        side = self.side
        if self.now is None:
            side.start(z, v)
        else:
            side.advance(*self.now[1:])
        self.now = (float(t), float(z), float(v))
        due, self.horizon_error = self._due, None
        while due and due[0][0] < t - 0.5 * self.dt:
            due.popleft()  # its sample never came
        if due and due[0][0] <= t + 0.5 * self.dt:
            self.horizon_error = float(force) - due.popleft()[1]
        # Unfiltered: a low-pass on the error (tried at 5 and 20 Hz) did not make an
        # underestimated head mass stable and cost accuracy with the exact model.
        if self.pin_head and force > 0.0:
            # Closed-loop observer: the contact is the model's (penalty, stiffness k),
            # so the measured force says where the real panhead is, z + F / k. Put the
            # model's there: its state then follows the real one whatever the model's
            # masses, and only the horizon runs open-loop on them.
            x = side.x.copy()
            n = side.pantograph.n
            head = float(z) + float(force) / side.contact.stiffness
            x[n - 1] = head
            if self._head is not None:
                x[2 * n - 1] += PIN_VELOCITY * ((head - self._head) / self.dt - x[2 * n - 1])
            self._head = head
            side.x = x
        self.error = float(force) - side.stepper.contact_force(side.x, z, v)

    def forces(self, steps: int) -> list[float]:
        """Predicted contact forces at the ends of the next ``steps`` periods (N)."""
        if self.now is None:
            raise RuntimeError('PantographPredictor.forces before the first observe()')
        t, z, v = self.now
        act = self.actuator
        sub = max(1, int(round(self.dt / act.h)))
        out = self._compiled(steps, sub) if self._kernel else None
        if out is None:
            out = self._stepped(steps, sub)
        self._due.append((float(t) + steps * self.dt, out[-1]))
        # Commands older than the delay before now never act again: drop them (with a
        # measured acceleration nothing else steps this model, so its history would
        # grow without end).
        act._delayed(float(t) + 0.5 * act.h - act.model.delay)
        return out

    def _stepped(self, steps: int, sub: int) -> list[float]:
        """Return :meth:`forces` stepped in Python on the models, put back as they were."""
        side, act = self.side, self.actuator
        t, z, v = self.now
        saved = (act.t, act.z, act.v, act.a, act.u_applied, list(act._times),
                 list(act._values), act.saturated)
        x, t_side, f_side = side.x, side.t, side.force
        act.t, act.z, act.v = float(t), float(z), float(v)
        out = []
        zs, vs = float(z), float(v)
        for _ in range(steps):
            for _ in range(sub):
                act.substep()
            side.advance(zs, vs)
            zs, vs = act.z, act.v
            out.append(side.stepper.contact_force(side.x, zs, vs) + self.error)
        side.x, side.t, side.force = x, t_side, f_side
        (act.t, act.z, act.v, act.a, act.u_applied, act._times, act._values,
         act.saturated) = saved
        return out

    def _compiled(self, steps: int, sub: int) -> list[float] | None:
        """Return :meth:`forces` from the compiled loop (rig/kernels.py), or None.

        None where it does not apply: interpolated commands, or a period that leaves
        the pantograph's exact linear update (the Python steps resolve it).
        """
        from panto_ros.physics.rig import kernels
        act, side = self.actuator, self.side
        values = act._values
        if any(val.__class__ is not float for val in values):
            return None
        t, z, v = self.now
        m = act.model
        st = side.stepper
        se = getattr(side.pantograph, 'stroke_end', None)
        lo, hi = m.stroke
        out = np.empty(steps)
        done = kernels.panto_horizon(
            float(t), float(z), float(v), np.array(act._times), np.array(values), act.h,
            sub, m.delay, act._p00, act._p01, act._p10, act._p11, act._g0, act._g1,
            m.velocity_limit, lo, hi, side.x, st._phi_contact, st._phi_free,
            side.pantograph._ih, side.pantograph._iv, -math.inf if se is None else se[0],
            math.inf if se is None else se[1], side.contact.stiffness, side.contact.damping,
            self.dt, self.error, out)
        return out.tolist() if done == steps else None

