"""The coupled pantograph-catenary step, shared by the batch simulator and the nodes.

The step is split into the two halves that run in different processes in the HIL loop,
``PantographSide`` and ``CatenarySide``; ``simulate()`` composes exactly these halves, so
a lockstep DDS run reproduces it value for value. Several pantographs on one line: one
``PantographSide`` each, one ``CatenarySide`` with their contact points. The monolithic
variant (``simulate_monolithic``: line, penalty contact and a linear pantograph in one
Newmark step, EN 50318's reference computation) is at the end. The call sequence:
docs/hil_protocol.md, "The coupled step".
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable

import numpy as np

from panto_ros.physics import quality
from panto_ros.physics.catenary.base import Catenary
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.integrate import make_stepper
from panto_ros.physics.pantograph.base import Pantograph


class PantographSide:
    """The pantograph half of the coupled step (the ``pantograph_sim`` node's physics)."""

    def __init__(self, pantograph: Pantograph, contact: PenaltyContact, dt: float,
                 substeps: int = 4, exact: bool = True):
        self.pantograph = pantograph
        self.contact = contact
        self.stepper = make_stepper(pantograph, contact, dt, substeps, exact)
        self.dt = dt
        self.t = 0.0
        self.x = None
        self.force = 0.0

    def initial_force(self, z_wire0: float = 0.0) -> float:
        """Return the static contact force against the wire held at ``z_wire0``."""
        x = self.pantograph.static_state(z_wire0, self.contact.stiffness)
        return self.stepper.contact_force(x, z_wire0, 0.0)

    def start(self, z_wire: float, v_wire: float, t0: float = 0.0) -> float:
        """Settle statically on the wire as the line reports it; return the force."""
        self.t = t0
        self.x = self.pantograph.static_state(z_wire, self.contact.stiffness)
        self.force = self.stepper.contact_force(self.x, z_wire, v_wire)
        return self.force

    def advance(self, z_wire: float, v_wire: float, actuator: float = 0.0) -> float:
        """Advance one tick against the wire at the tick start; return the new force."""
        self.x, self.force = self.stepper.step_force(self.t, self.x, z_wire, v_wire, actuator)
        self.t += self.dt
        return self.force

    def head(self) -> tuple[float, float]:
        """Panhead height and velocity now."""
        return self.pantograph.head(self.x)

    # -------------------------------------------- several contact wires (overlaps)
    # ``wires``: per wire slot of the line, (z, v) or None where that wire is absent.
    # The panhead is in penalty contact with each wire; ``force`` is the sum.
    def start_wires(self, wires, t0: float = 0.0) -> list[float]:
        """Settle statically on the lower wire; return each wire's force."""
        z_low = min(w[0] for w in wires if w is not None)
        self.t = t0
        self.x = self.pantograph.static_state(z_low, self.contact.stiffness)
        out = [self.stepper.contact_force(self.x, *w) if w is not None else 0.0
               for w in wires]
        self.force = sum(out)
        return out

    def advance_wires(self, wires, actuator: float = 0.0) -> list[float]:
        """Advance one tick against every present wire; return each wire's force."""
        idx = [i for i, w in enumerate(wires) if w is not None]
        out = [0.0] * len(wires)
        if len(idx) == 1:      # one wire: exactly the single-wire tick
            out[idx[0]] = self.advance(*wires[idx[0]], actuator)
            return out
        self.x = self.stepper.step_wires(self.t, self.x, [wires[i] for i in idx], actuator)
        self.t += self.dt
        for i in idx:
            z, v = wires[i]
            out[i] = self.stepper.contact_force(self.x, z + v * self.dt, v)
        self.force = sum(out)
        return out


class CatenarySide:
    """The line half of the coupled step (the ``catenary`` node's physics).

    One contact point (the default) uses ``start(F0)`` and ``advance(F)``, each
    returning the wire state ``(z, v)`` at the contact point.

    Several contact points (N pantographs on one line, ``offsets`` given):

    - ``offsets``: the along-track position of each contact point relative to
      pantograph 1's, in m (``offsets[0] == 0``; a pantograph ``spacing`` metres behind
      has ``-spacing``). ``x0`` and ``position`` stay pantograph 1's;
      ``positions`` lists all of them (m, floats, at the line's current time).
    - ``start_multi(forces)``: ``forces[i]`` is pantograph i's static contact force
      (N); the line settles under all of them and returns ``[(z_i, v_i)]``, the wire
      height (m) and its rate along the path (m/s) at each contact point.
    - ``advance_multi(forces)``: one tick under ``forces[i]`` (N, the contact forces at
      t_n+1 from each pantograph's ``PantographSide.advance``); returns ``[(z_i, v_i)]``
      at t_n+1. A node collects the N forces of a tick (same stamp) before calling it.
    - ``n_contacts`` is N. The line models that couple N points implement
      ``Catenary.reset_multi/step_multi/wires`` (the FE line and its moving window;
      the simple line keeps independent points, it has no waves to couple them).
    """

    def __init__(self, catenary: Catenary, speed: float, dt: float, x0: float = 0.0,
                 offsets=None, ramp: float = 0.0):
        if not speed >= 0:
            raise ValueError(f'train speed must be >= 0, got {speed!r}')
        if not ramp >= 0:
            raise ValueError(f'speed ramp distance must be >= 0, got {ramp!r}')
        # The train accelerates uniformly from rest to ``speed`` over ``ramp`` metres (a
        # rig's ramp-in), then runs at ``speed``; 0: at speed from t0 (the default).
        self.ramp = float(ramp)
        self.catenary = catenary
        self.speed = float(speed)
        self.dt = float(dt)
        self.x0 = float(x0)
        self.n = 0
        off = np.zeros(1) if offsets is None else np.asarray(offsets, dtype=float)
        if off.ndim != 1 or off.size == 0 or off[0] != 0.0 or not np.all(np.isfinite(off)):
            raise ValueError(f'offsets must start with 0 (pantograph 1), got {offsets!r}')
        self.offsets = off

    @property
    def n_contacts(self) -> int:
        """Number of contact points (pantographs) on the line."""
        return self.offsets.size

    def position_at(self, n: int) -> float:
        """Train (contact point) position at step ``n`` (m)."""
        t = n * self.dt
        if self.ramp > 0 and self.speed > 0:
            t_ramp = 2.0 * self.ramp / self.speed
            if t < t_ramp:
                return self.x0 + 0.5 * self.speed / t_ramp * t * t
            return self.x0 + self.ramp + self.speed * (t - t_ramp)
        return self.x0 + self.speed * t

    @property
    def position(self) -> float:
        """Train (pantograph 1's contact point) position along the track (m)."""
        return self.position_at(self.n)

    @property
    def speed_now(self) -> float:
        """Train speed now (m/s): ``speed`` once past the ramp."""
        if self.ramp > 0 and self.speed > 0:
            t_ramp = 2.0 * self.ramp / self.speed
            return self.speed * min(1.0, self.n * self.dt / t_ramp)
        return self.speed

    @property
    def positions(self) -> np.ndarray:
        """Every contact point's position along the track (m)."""
        return self.position + self.offsets

    @property
    def time(self) -> float:
        """Simulated time of the line (s)."""
        return self.n * self.dt

    def start(self, static_force: float) -> tuple[float, float]:
        """Settle under ``static_force`` at the start position; return the wire state."""
        self.n = 0
        self.catenary.reset(self.x0, static_force)
        self.catenary.prepare(self.dt)
        return self.catenary.wire()

    def advance(self, force: float) -> tuple[float, float]:
        """Advance one tick under ``force``; return the wire state at the new time."""
        self.n += 1
        self.catenary.step(self.dt, self.position_at(self.n), force)
        return self.catenary.wire()

    def predict_ahead(self) -> bool:
        """Do the next tick's force-free part now (``Catenary.predict_ahead``); whether done.

        The next ``advance*`` gives the same result to the bit either way; a node calls
        this once it has answered a tick, so the pantograph does not wait for that part.
        """
        return self.catenary.predict_ahead(self.dt, self.position_at(self.n + 1)
                                           + self.offsets)

    def start_multi(self, static_forces) -> list[tuple[float, float]]:
        """Settle under every pantograph's static force; return each wire state."""
        self._check_forces(static_forces)
        self.n = 0
        self.catenary.reset_multi(self.positions, static_forces)
        self.catenary.prepare(self.dt)
        return self.catenary.wires()

    def advance_multi(self, forces) -> list[tuple[float, float]]:
        """Advance one tick under every contact force; return each wire state."""
        self._check_forces(forces)
        self.n += 1
        self.catenary.step_multi(self.dt, self.positions, forces)
        return self.catenary.wires()

    def start_wires(self, static_force: float) -> list:
        """Settle under ``static_force``; return every wire slot's state (or None)."""
        self.n = 0
        self.catenary.reset(self.x0, static_force)
        self.catenary.prepare(self.dt)
        return self.catenary.wire_states()

    def advance_wires(self, forces) -> list:
        """Advance one tick, wire slot i under ``forces[i]``; return the wire states."""
        self.n += 1
        self.catenary.step_wires(self.dt, self.position, forces)
        return self.catenary.wire_states()

    def advance_split(self, force: float, stiffness: float) -> list:
        """Advance one tick under a total contact force; return the wire states.

        For a node that receives only the sum of the per-wire penalty forces: each
        wire's share is recovered from the wire states sent last
        (``overlap.split_force``: exact for a penalty of ``stiffness`` without contact
        damping, to rounding).
        """
        from panto_ros.physics.catenary.overlap import split_force
        forces = split_force(force, self.catenary.wire_states(), stiffness, self.dt)
        return self.advance_wires(forces)

    def _check_forces(self, forces) -> None:
        if len(forces) != self.n_contacts:
            raise ValueError(f'{len(forces)} contact force(s) for {self.n_contacts} '
                             'contact point(s)')

    def finished(self, distance: float) -> bool:
        """Whether the train has covered ``distance`` metres or reached the line's end."""
        lead = self.position + float(self.offsets.max())
        return (self.position - self.x0 >= distance - 1e-9
                or lead >= self.catenary.length - 1e-9)


@dataclass
class SimulationResult:
    """Time histories of a batch run, one sample per tick from t_1 on.

    A streamed run (``simulate(record=False)``) keeps no histories: the arrays are
    empty, ``streamed`` holds the quality report computed on the way and
    ``final_time`` the simulated time. A run with several pantographs has one result
    per pantograph in ``pantographs`` (pantograph 1, the leading one, first); the
    top-level fields are pantograph 1's.
    """

    time: np.ndarray
    position: np.ndarray
    force: np.ndarray
    head_z: np.ndarray
    head_v: np.ndarray
    wire_z: np.ndarray
    wire_v: np.ndarray
    speed: float
    dt: float
    initial_force: float
    evaluation_window: tuple[float, float] | None = None
    states: np.ndarray | None = field(default=None, repr=False)
    streamed: quality.QualityReport | None = None
    final_time: float | None = None
    pantographs: list['SimulationResult'] = field(default_factory=list, repr=False)
    #: A line with overlaps (``wire_slots`` > 1): per tick and wire slot, the wire's
    #: contact force (N, they sum to ``force``) and height at the contact point (m, NaN
    #: where that wire is absent); ``wire_z`` is then the lower wire's.
    wire_forces: np.ndarray | None = field(default=None, repr=False)
    wire_heights: np.ndarray | None = field(default=None, repr=False)

    def quality(self, filter_hz: float | None = None,
                window: tuple[float, float] | None | str = 'default') -> quality.QualityReport:
        """Quality report; the window defaults to the line's evaluation window."""
        if self.streamed is not None:
            if filter_hz != self.streamed.filter_hz or (
                    window != 'default' and window != self.streamed.window):
                raise ValueError('a streamed run has only the report it was run with '
                                 f'(filter {self.streamed.filter_hz}, window '
                                 f'{self.streamed.window}); pass them to simulate()')
            return self.streamed
        if window == 'default':
            window = self.evaluation_window
        return quality.compute(self.force, self.position, time=self.time,
                               filter_hz=filter_hz, fs=1.0 / self.dt, window=window)

    @property
    def simulated_time(self) -> float:
        """Simulated time at the end of the run (s)."""
        return float(self.time[-1]) if self.time.size else float(self.final_time or 0.0)


class _Stream:
    """Quality indices accumulated block by block (bounded memory for any distance).

    With a low-pass, each block is filtered zero-phase together with ``PAD`` seconds of
    the blocks around it and only its own samples are kept: the filter's edge
    transient has decayed far below the statistics' resolution within the pad.
    """

    PAD = 1.0       # s of neighbouring samples each side of a filtered block
    BLOCK = 20_000  # samples per block

    def __init__(self, window, filter_hz, fs):
        self.q = quality.StreamingQuality(window=window)
        self.filter_hz = filter_hz
        self.fs = fs
        self.pad = int(round(self.PAD * fs)) if filter_hz else 0
        self.prev = None   # the block waiting for its right pad (t, x, f)
        self.tail = None   # the last ``pad`` samples before ``prev``

    def add(self, t, x, f) -> None:
        if not self.filter_hz:
            self.q.add_block(t, x, f)
            return
        # Copies: the caller reuses its block buffer.
        block = (np.array(t), np.array(x), np.array(f))
        if self.prev is not None:
            self._emit(self.prev, block[2][:self.pad])
        self.prev = block

    def _emit(self, block, right) -> None:
        t, x, f = block
        left = self.tail if self.tail is not None else np.zeros(0)
        full = np.concatenate([left, f, right])
        ff = quality.lowpass(full, self.fs, self.filter_hz)[left.size:left.size + f.size]
        self.q.add_block(t, x, ff, f)
        self.tail = np.concatenate([left, f])[-self.pad:]

    def report(self) -> quality.QualityReport:
        if self.prev is not None:
            self._emit(self.prev, np.zeros(0))
            self.prev = None
        return self.q.report(self.filter_hz)


def simulate(pantograph: Pantograph | None, catenary: Catenary, *, speed: float,
             distance: float | None = None, dt: float = 1e-3, substeps: int = 4,
             contact: PenaltyContact | None = None, x0: float | None = None,
             actuator: Callable[[float], float] | None = None,
             record_states: bool = False, exact: bool = True,
             pantographs: list[Pantograph] | None = None, spacing: float = 0.0,
             record: bool = True, filter_hz: float | None = None,
             window: tuple[float, float] | None | str = 'default') -> SimulationResult:
    """Run the coupled step from t0 until the train has covered ``distance`` metres.

    Parameters
    ----------
    pantograph : Pantograph or None
        The pantograph model (None when ``pantographs`` is given).
    catenary : Catenary
        The line; an endless one (``length`` infinite) needs ``distance``.
    speed : float
        Train speed (m/s), > 0.
    distance : float, optional
        Distance to run (m); defaults to the rest of the line from ``x0``.
    dt : float
        Tick (s), default 1 ms.
    substeps : int
        Runge-Kutta sub-steps per tick for nonlinear models.
    contact : PenaltyContact, optional
        Contact law (default: EN 50318's 50 kN/m penalty).
    x0 : float, optional
        Start position of pantograph 1's contact point (m); defaults to
        ``(N - 1) * spacing`` so the last pantograph starts at 0.
    actuator : callable, optional
        ``actuator(t)`` is the actuator force (N) over the tick starting at t, applied
        to every pantograph.
    record_states : bool
        Keep every pantograph state (``states``).
    exact : bool
        Exact linear update for linear models (integrate.py).
    pantographs : list of Pantograph, optional
        Several pantographs on one line, pantograph 1 (leading) first; each gets its own
        ``PantographSide``, the line couples their contact points.
    spacing : float
        Distance (m) between consecutive pantographs, pantograph i+1 behind pantograph i.
    record : bool
        Keep the time histories (default). False streams the quality indices in
        blocks instead (memory independent of the distance); the report then uses
        ``filter_hz`` and ``window``.
    filter_hz : float, optional
        Low-pass of a streamed report (s); ignored when ``record``.
    window : (float, float) or None or 'default'
        Evaluation window of a streamed report (default: the line's).

    Returns
    -------
    SimulationResult
        Pantograph 1's histories (or streamed report), with one result per pantograph
        in ``pantographs`` when several were given.
    """
    contact = contact or PenaltyContact()
    models = list(pantographs) if pantographs else [pantograph]
    x0, distance, offsets = _run_extent(models, catenary, speed, distance, x0, spacing)
    n_p = len(models)
    for m in models:
        m.set_speed(speed)
    if getattr(catenary, 'wire_slots', 1) > 1:
        return _simulate_wires(models[0], catenary, contact, speed=speed, distance=distance,
                               dt=dt, substeps=substeps, x0=x0, actuator=actuator,
                               exact=exact, record=record, filter_hz=filter_hz,
                               window=window, record_states=record_states)
    sides = [PantographSide(m, contact, dt, substeps, exact) for m in models]
    line = CatenarySide(catenary, speed, dt, x0, offsets if n_p > 1 else None)
    f0, wires = _settle(sides, line)
    n_steps = int(round(distance / (speed * dt)))
    ev, window = _windows(catenary, x0 + distance + 0.5 * speed * dt, window)
    rows = _Histories(models, n_steps, dt, record, record_states, window, filter_hz)
    _run_ticks(sides, line, wires, n_steps, actuator, rows)
    results = rows.results(speed, dt, f0, ev, line.time)
    main = results[0]
    if n_p > 1:
        main.pantographs = results
    return main


def _run_extent(models, catenary: Catenary, speed: float, distance: float | None,
                x0: float | None, spacing: float) -> tuple[float, float, np.ndarray]:
    """Check the run's arguments; return pantograph 1's start, the distance, the offsets."""
    if any(m is None for m in models):
        raise ValueError('simulate() needs a pantograph or a list of pantographs')
    n_p = len(models)
    if not spacing >= 0 or (n_p > 1 and not spacing > 0):
        raise ValueError(f'spacing must be > 0 m between pantographs, got {spacing!r}')
    if n_p > 1 and not catenary.multi_contact:
        raise ValueError(f'the {catenary.name or type(catenary).__name__!r} line takes one '
                         f'pantograph, not {n_p}')
    offsets = -spacing * np.arange(n_p)
    if x0 is None:
        x0 = (n_p - 1) * spacing
    if distance is None:
        if not math.isfinite(catenary.length):
            raise ValueError(f'the line {catenary.name!r} never ends: give a distance')
        distance = catenary.length - x0
    if not distance > 0:
        raise ValueError(f'distance must be > 0, got {distance!r}')
    if speed <= 0:
        raise ValueError(f'speed must be > 0 for a run over a distance, got {speed!r}')
    if x0 + distance > catenary.length + 1e-9:
        raise ValueError(f'the line is {catenary.length:g} m long; cannot run '
                         f'{distance:g} m from {x0:g} m')
    if x0 + offsets[-1] < -1e-9:
        raise ValueError(f'pantograph {n_p} would start at {x0 + offsets[-1]:g} m, before '
                         'the line starts')
    return x0, distance, offsets


def _windows(catenary: Catenary, end: float, window):
    """Return the line's evaluation window and the report's (``window``, or the line's).

    An endless line evaluates from its first evaluated span to the run's ``end``.
    """
    ev = catenary.evaluation_window()
    if ev is not None and not math.isfinite(ev[1]):
        ev = (ev[0], end)
    return ev, (ev if window == 'default' else window)


def _settle(sides: list[PantographSide], line: CatenarySide) -> tuple[list, list]:
    """Run the t0 handshake: the static forces, the line under them, each side settled."""
    f0 = [side.initial_force(0.0) for side in sides]
    if len(sides) == 1:
        wires = [line.start(f0[0])]
    else:
        wires = line.start_multi(f0)
    for side, (zw, vw) in zip(sides, wires):
        side.start(zw, vw)
    return f0, wires


def _run_ticks(sides: list[PantographSide], line: CatenarySide, wires, n_steps: int,
               actuator, rows: '_Histories') -> None:
    """Run the ticks n -> n+1: every pantograph, then the line under all their forces.

    One loop with local names: this is the batch simulator's inner loop.
    """
    n_p = len(sides)
    outs, states, streams, block = rows.outs, rows.states, rows.streams, rows.block
    if n_p == 1:
        # One pantograph: the same steps without the lists and arrays of N contacts.
        _one_loop(sides[0], line, wires[0], actuator, n_steps, outs[0],
                  states[0] if states is not None else None, block,
                  streams[0] if streams is not None else None)
        return
    j = 0
    for i in range(n_steps):
        fa = actuator(sides[0].t) if actuator is not None else 0.0
        forces = [side.advance(zw, vw, fa) for side, (zw, vw) in zip(sides, wires)]
        wires = line.advance_multi(forces)
        t, xs = line.time, line.positions
        for k in range(n_p):
            zh, vh = sides[k].head()
            outs[k][j] = (t, xs[k], forces[k], zh, vh, wires[k][0], wires[k][1])
            if states is not None:
                states[k][i] = sides[k].x
        j += 1
        if streams is not None and (j == block or i == n_steps - 1):
            rows.hand_on(j)
            j = 0


class _Histories:
    """Each pantograph's row per tick (t, x, F, head z, v, wire z, v): kept or streamed."""

    def __init__(self, models, n_steps, dt, record, record_states, window, filter_hz):
        n_p = len(models)
        self.record = record
        self.block = n_steps if record else min(n_steps, _Stream.BLOCK)
        self.outs = [np.empty((self.block, 7)) for _ in range(n_p)]
        self.streams = (None if record else
                        [_Stream(window, filter_hz, 1.0 / dt) for _ in range(n_p)])
        self.states = ([np.empty((n_steps, m.n_state)) for m in models]
                       if record_states and record else None)

    def hand_on(self, j: int) -> None:
        """Hand the block's first ``j`` rows of each pantograph to its stream."""
        for out, stream in zip(self.outs, self.streams):
            o = out[:j]
            stream.add(o[:, 0], o[:, 1], o[:, 2])

    def results(self, speed, dt, f0, ev, final_time) -> list[SimulationResult]:
        """One result per pantograph: its histories, or its streamed report."""
        results = []
        for k, o in enumerate(self.outs):
            if self.record:
                r = SimulationResult(
                    time=o[:, 0], position=o[:, 1], force=o[:, 2], head_z=o[:, 3],
                    head_v=o[:, 4], wire_z=o[:, 5], wire_v=o[:, 6], speed=speed, dt=dt,
                    initial_force=f0[k], evaluation_window=ev,
                    states=self.states[k] if self.states is not None else None)
            else:
                e = np.zeros(0)
                r = SimulationResult(
                    time=e, position=e, force=e, head_z=e, head_v=e, wire_z=e, wire_v=e,
                    speed=speed, dt=dt, initial_force=f0[k], evaluation_window=ev,
                    streamed=self.streams[k].report(), final_time=final_time)
            results.append(r)
        return results


def _simulate_wires(pantograph, catenary, contact, *, speed, distance, dt, substeps, x0,
                    actuator, exact, record, filter_hz, window, record_states):
    """Run :func:`simulate` on a line with several contact wires (overlaps).

    The same partitioned step, with one penalty force per wire
    (``PantographSide.advance_wires``) and the line stepped under each
    (``CatenarySide.advance_wires``); the recorded force is their sum.
    """
    ns = int(catenary.wire_slots)
    side = PantographSide(pantograph, contact, dt, substeps, exact)
    line = CatenarySide(catenary, speed, dt, x0)
    f0 = side.initial_force(0.0)
    wires = line.start_wires(f0)
    side.start_wires(wires)
    n_steps = int(round(distance / (speed * dt)))
    ev, window = _windows(catenary, x0 + distance + 0.5 * speed * dt, window)
    block = n_steps if record else min(n_steps, _Stream.BLOCK)
    out = np.empty((block, 7 + 2 * ns))
    stream = None if record else _Stream(window, filter_hz, 1.0 / dt)
    states = np.empty((n_steps, pantograph.n_state)) if record_states and record else None
    nan = float('nan')
    j = 0
    for i in range(n_steps):
        fa = actuator(side.t) if actuator is not None else 0.0
        fw = side.advance_wires(wires, fa)
        wires = line.advance_wires(fw)
        zh, vh = side.head()
        zw, vw = min((w for w in wires if w is not None), key=lambda w: w[0])
        row = out[j]
        row[:7] = (line.time, line.position, side.force, zh, vh, zw, vw)
        row[7:7 + ns] = fw
        row[7 + ns:] = [w[0] if w is not None else nan for w in wires]
        if states is not None:
            states[i] = side.x
        j += 1
        if stream is not None and (j == block or i == n_steps - 1):
            o = out[:j]
            stream.add(o[:, 0], o[:, 1], o[:, 2])
            j = 0
    if record:
        o = out
        return SimulationResult(
            time=o[:, 0], position=o[:, 1], force=o[:, 2], head_z=o[:, 3], head_v=o[:, 4],
            wire_z=o[:, 5], wire_v=o[:, 6], speed=speed, dt=dt, initial_force=f0,
            evaluation_window=ev, states=states, wire_forces=o[:, 7:7 + ns],
            wire_heights=o[:, 7 + ns:])
    e = np.zeros(0)
    return SimulationResult(
        time=e, position=e, force=e, head_z=e, head_v=e, wire_z=e, wire_v=e, speed=speed,
        dt=dt, initial_force=f0, evaluation_window=ev, streamed=stream.report(),
        final_time=line.time)


def _one_loop(side: PantographSide, line: CatenarySide, wire, actuator, n_steps: int,
              out: np.ndarray, states: np.ndarray | None, block: int, stream) -> None:
    """Run ``simulate()``'s ticks for one pantograph (rows of ``out`` as its loop's)."""
    advance, head, line_advance = side.advance, side.head, line.advance
    position_at, dt = line.position_at, line.dt
    zw, vw = wire
    last = n_steps - 1
    j = 0
    for i in range(n_steps):
        fa = actuator(side.t) if actuator is not None else 0.0
        f = advance(zw, vw, fa)
        zw, vw = line_advance(f)
        zh, vh = head()
        n = line.n
        out[j] = (n * dt, position_at(n), f, zh, vh, zw, vw)
        if states is not None:
            states[i] = side.x
        j += 1
        if stream is not None and (j == block or i == last):
            stream.add(out[:j, 0], out[:j, 1], out[:j, 2])
            j = 0


class NewmarkPantograph:
    """A linear pantograph (``linear_mck``) integrated by the same Newmark rule.

    The constant load (static uplift) and the contact-force input vector are read from
    the model's ``rhs`` so any linear model with a single contact point fits.
    """

    def __init__(self, pantograph, dt: float, contact_stiffness: float):
        mck = pantograph.linear_mck()
        if mck is None:
            raise ValueError(f'{pantograph.name or "pantograph"} is not linear: the '
                             'monolithic FE step needs linear_mck()')
        M, C, K = (np.asarray(m, dtype=float) for m in mck)
        n = M.shape[0]
        self.n = n
        z = np.zeros(2 * n)
        r0 = pantograph.rhs(0.0, z, 0.0, 0.0)[n:]
        r1 = pantograph.rhs(0.0, z, 1.0, 0.0)[n:]
        self.f0 = M @ r0
        self.b = M @ (r1 - r0)           # response vector of +1 N contact force
        sel = np.zeros(n)
        for i in range(n):
            e = np.zeros(2 * n)
            e[i] = 1.0
            sel[i] = pantograph.head(e)[0]
        self.sel = sel
        self.M, self.C, self.K = M, C, K
        self.pantograph = pantograph
        self.kc = contact_stiffness
        self.dt = dt
        a0, a1 = 4.0 / dt ** 2, 2.0 / dt
        self.A = K + a0 * M + a1 * C
        self.Ainv = np.linalg.inv(self.A)
        self.h = self.Ainv @ self.b
        self.ch = -float(sel @ self.h)
        # The step as one linear map of the state z = (y, yd, ydd): the head-free
        # prediction y0 = P z + c0, and z' = W_y y' + W_z z with y' = y0 + h F.
        eye, zero = np.eye(n), np.zeros((n, n))
        P = self.Ainv @ np.hstack([a0 * M + a1 * C, (4.0 / dt) * M + C, M])
        c0 = self.Ainv @ self.f0
        Wy = np.vstack([eye, a1 * eye, a0 * eye])
        Wz = np.block([[zero, zero, zero], [-a1 * eye, -eye, zero],
                       [-a0 * eye, -(4.0 / dt) * eye, -eye]])
        self._R = Wy @ P + Wz
        self._r0 = Wy @ c0
        self._rF = Wy @ self.h
        self._sel_P = sel @ P
        self._sel_c0 = float(sel @ c0)
        self.z = np.zeros(3 * n)

    @property
    def y(self) -> np.ndarray:
        """Displacements."""
        return self.z[:self.n]

    @property
    def yd(self) -> np.ndarray:
        """Velocities."""
        return self.z[self.n:2 * self.n]

    @property
    def ydd(self) -> np.ndarray:
        """Accelerations."""
        return self.z[2 * self.n:]

    def settle(self, wire_height: float) -> None:
        """Settle in the static state pressed on a wire at ``wire_height``."""
        x = self.pantograph.static_state(wire_height, self.kc)
        self.z = np.zeros(3 * self.n)
        self.z[:self.n] = np.asarray(x[:self.n], dtype=float)

    def static_force(self, wire_height: float) -> float:
        """Contact force of the static state on a wire at ``wire_height``."""
        x = self.pantograph.static_state(wire_height, self.kc)
        return self.kc * max(0.0, float(self.sel @ x[:self.n]) - wire_height)

    def predict(self, dt: float) -> tuple[float, float]:
        """Head height at t_n+1 without contact force, and its drop per newton."""
        if dt != self.dt:
            raise ValueError('pantograph built for another time step')
        z = self.z
        self._z0 = self._R @ z
        self._z0 += self._r0
        return float(self._sel_P @ z) + self._sel_c0, self.ch

    def finish(self, force: float) -> None:
        """Complete the step with the contact force solved for."""
        z = self._rF * force
        z += self._z0
        self.z = z

    def head(self) -> tuple[float, float]:
        """Head height and velocity."""
        return float(self.sel @ self.y), float(self.sel @ self.yd)


def simulate_monolithic(cat, pantograph: Pantograph, *, speed: float, dt: float, x0: float,
                        x1: float, contact_stiffness: float | None = None) -> dict:
    """Monolithic run of a linear pantograph on the FE line from ``x0`` to ``x1``.

    Line, penalty contact and pantograph are solved in one Newmark step
    (``cat.coupled_step``), the EN 50318 reference computation; ``cat`` is a
    FemCatenary or its moving window.

    Parameters
    ----------
    cat : FemCatenary or MovingWindowFem
        The line (its ``contact_stiffness`` is set to the one used).
    pantograph : Pantograph
        A linear model (``linear_mck()``).
    speed, dt : float
        Train speed (m/s) and step (s).
    x0, x1 : float
        Start and end positions (m); the run starts from the static equilibrium of
        line and pantograph at ``x0``.
    contact_stiffness : float, optional
        Penalty stiffness (N/m); default the line's.

    Returns
    -------
    dict
        ``time``, ``position``, ``force``, ``head_z``, ``wire_z`` (one per step),
        ``uplift`` (contact-wire displacement at the supports ``support_x``,
        steps x supports), ``dt``, ``speed``; on a line with overlaps also
        ``wire_forces`` (steps x wires, N).
    """
    kc = contact_stiffness or cat.contact_stiffness
    cat.contact_stiffness = kc
    panto = NewmarkPantograph(pantograph, dt, kc)
    _monolithic_rest(cat, panto, x0)
    return _monolithic_steps(cat, panto, speed, dt, x0, x1)


def _monolithic_rest(cat, panto: NewmarkPantograph, x0: float) -> None:
    """Put line and pantograph in their joint static equilibrium at ``x0``."""
    f = panto.static_force(0.0)
    for _ in range(20):
        cat.reset(x0, f)
        w0 = cat.wire()[0]
        f_new = panto.static_force(w0)
        if abs(f_new - f) < 1e-9:
            break
        f = f_new
    cat.reset(x0, f)
    panto.settle(cat.wire()[0])


def _monolithic_steps(cat, panto: NewmarkPantograph, speed: float, dt: float, x0: float,
                      x1: float) -> dict:
    """Step line and pantograph together from ``x0`` to ``x1``; the histories."""
    n = int(round((x1 - x0) / (speed * dt)))
    out = np.empty((n, 5))
    windowed = hasattr(cat, 'support_uplift_at')
    if windowed:  # the supports the run passes, read while the window holds them
        sx = cat.supports_from(x0, x1)
    else:
        sx = cat.support_x.copy()
        sup = 4 * cat.support_nodes
    up = np.empty((n, sx.size))
    slots = getattr(cat, 'wire_slots', 1)
    wf = np.empty((n, slots)) if slots > 1 else None
    for i in range(n):
        x = x0 + speed * dt * (i + 1)
        F = cat.coupled_step(dt, x, panto)
        out[i] = ((i + 1) * dt, x, F, panto.head()[0], cat.wire()[0])
        up[i] = cat.support_uplift_at(sx) if windowed else cat.u[sup]
        if wf is not None:
            wf[i] = cat.wire_forces()
    res = {'time': out[:, 0], 'position': out[:, 1], 'force': out[:, 2],
           'head_z': out[:, 3], 'wire_z': out[:, 4], 'uplift': up,
           'support_x': sx, 'dt': dt, 'speed': speed}
    if wf is not None:  # a line with overlaps: each wire's force (they sum to force)
        res['wire_forces'] = wf
    return res
