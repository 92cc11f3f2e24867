"""``panto rig``: the rig in the loop, without a rig.

- ``panto rig fidelity [--delay-ms D] [--natural-hz F] [--sweep] [--json]``: the issue-9
  fidelity case (en50318_reference on en50318_modal_window at 250 km/h, actuator
  damping 0.7, 2 kg segment, 0.5 N rms load-cell noise) through the virtual rig with
  and without compensation, against the pure simulation; ``--sweep`` adds the
  compensated loop at delays 0-10 ms and the largest delay at which s stays within 5 %.
- ``panto rig identify BAG``: delay, natural frequency and damping of the actuator from
  a recorded chirp or step (actuator command against actuator state).
- ``panto rig excite BAG``: run the virtual rig's actuator through a chirp or steps and
  write the command and state topics as a rosbag2 bag (what ``identify`` reads).
- ``panto rig frf OUT.yaml``: the pantograph's frequency response measured through the
  segment (stepped sine about a static contact point; apparent mass and receptance),
  on the batch virtual rig with ``--pantograph`` pressing on it; with ``--hardware
  virtual`` (virtual_rig) or ``external`` (the rig's own drivers) over the hardware
  topics by rig_bridge's frf task, supervised as in ``panto run --rig``.
- ``panto rig fit MEASUREMENT.yaml -o PANTOGRAPH.yaml``: a 2- or 3-mass lumped model
  fitted to that measurement, written as a pantograph config (the bridge's
  ``pantograph`` parameter takes its path).
"""

from __future__ import annotations

import json
import math

import numpy as np

from panto_ros.physics.params import ConfigError

COMMAND_TOPIC = 'rig/actuator/command'
STATE_TOPIC = 'rig/actuator/state'
JOINT = 'wire_segment'
KEYS = ('fm', 's', 'max', 'min')
#: The models of the fidelity case (physics.rig.loop.FIDELITY_CASE), by config name.
FIDELITY_MODELS = {'pantograph': 'en50318_reference', 'catenary': 'en50318_modal_window'}


def add_arguments(parser) -> None:
    """Add the ``rig`` subcommands."""
    sub = parser.add_subparsers(dest='rig_command', metavar='ACTION')
    sub.required = True
    for add in (_add_fidelity, _add_identify, _add_excite, _add_frf, _add_fit):
        add(sub)


def _add_fidelity(sub) -> None:
    f = sub.add_parser('fidelity', help='virtual-rig loop against the pure simulation')
    f.add_argument('--delay-ms', type=float, default=5.0, help='actuator delay (default 5)')
    f.add_argument('--natural-hz', type=float, default=40.0,
                   help='actuator natural frequency (default 40)')
    f.add_argument('--rig', default='virtual', help='rig config: name or path (default '
                   'virtual)')
    f.add_argument('--predictor', default=None, choices=['taylor', 'line', 'model'],
                   help="compensated run's predictor (default: the rig config's)")
    f.add_argument('--sweep', action='store_true',
                   help='also run the compensated loop at delays 0, 1, ... 10 ms')
    f.add_argument('--seed', type=int, default=0, help='load-cell noise seed')
    f.add_argument('--json', action='store_true', help='print one JSON object')
    f.set_defaults(_rig=run_fidelity)


def _add_identify(sub) -> None:
    i = sub.add_parser('identify', help='actuator delay and dynamics from a bag')
    i.add_argument('bag', help='rosbag2 folder or .mcap with the command and the state')
    i.add_argument('--command-topic', default=COMMAND_TOPIC,
                   help=f'std_msgs/Float64MultiArray topic (default {COMMAND_TOPIC})')
    i.add_argument('--state-topic', default=STATE_TOPIC,
                   help=f'sensor_msgs/JointState topic (default {STATE_TOPIC})')
    i.add_argument('--joint', default=None,
                   help='joint name in the state (default: the only one besides a '
                        'command echo)')
    i.add_argument('--max-delay-ms', type=float, default=50.0)
    i.add_argument('--json', action='store_true', help='print one JSON object')
    i.set_defaults(_rig=run_identify)


def _add_excite(sub) -> None:
    e = sub.add_parser('excite', help="record the virtual rig's actuator in a bag")
    e.add_argument('bag', help='bag folder to write')
    e.add_argument('--rig', default='virtual', help='rig config (default virtual)')
    e.add_argument('--signal', choices=['chirp', 'steps'], default='chirp')
    e.add_argument('--amplitude-mm', type=float, default=3.0)
    e.add_argument('--duration', type=float, default=4.0, help='chirp length, s')
    e.add_argument('--delay-ms', type=float, default=None, help="override the rig's delay")
    e.add_argument('--natural-hz', type=float, default=None)
    e.add_argument('--damping', type=float, default=None)
    e.add_argument('--overwrite', action='store_true')
    e.set_defaults(_rig=run_excite)


def _add_frf(sub) -> None:
    r = sub.add_parser('frf', help="the pantograph's frequency response through the segment")
    r.add_argument('out', help='measurement file to write (YAML)')
    r.add_argument('--rig', default='virtual', help='rig config: name or path (default '
                   'virtual)')
    r.add_argument('--pantograph', default='en50318_reference',
                   help='the pantograph the virtual rig simulates (name or YAML path)')
    r.add_argument('--z0', type=float, default=0.0,
                   help='static contact height of the segment (m, default 0)')
    r.add_argument('--fmin', type=float, default=pid_defaults()[0], help='lowest frequency (Hz)')
    r.add_argument('--fmax', type=float, default=pid_defaults()[1],
                   help='highest frequency (Hz)')
    r.add_argument('--points', type=int, default=pid_defaults()[2],
                   help='log-spaced frequencies')
    r.add_argument('--max-amplitude-mm', type=float, default=20.0,
                   help='largest segment amplitude (mm, default 20)')
    r.add_argument('--force-share', type=float, default=0.25,
                   help='largest force amplitude as a share of the static force (default '
                        '0.25: the contact holds with margin)')
    r.add_argument('--true-rig', default=None,
                   help='the rig the virtual rig simulates when it is not --rig (an '
                        'actuator identified with some error; default: --rig)')
    r.add_argument('--seed', type=int, default=0, help='load-cell noise seed')
    r.add_argument('--hardware', choices=('batch', 'virtual', 'external'), default='batch',
                   help="'batch' (default): the virtual rig in this process; 'virtual': "
                        "virtual_rig and rig_bridge's frf task over the hardware topics; "
                        "'external': rig_bridge alone, the rig's own drivers publish "
                        'rig/load_cell and rig/actuator/state (as panto run --hardware '
                        'external); exit 3 on a trip, 7 if then not parked')
    r.add_argument('--mode', choices=('realtime', 'lockstep'), default='realtime',
                   help='with --hardware virtual|external: realtime (default) or lockstep '
                        '(the rig answers each command: deterministic)')
    r.add_argument('--rate', type=float, default=1000.0, metavar='HZ',
                   help='sample rate of the bridge (and virtual_rig), Hz (default 1000)')
    r.add_argument('--bag', default=None, metavar='DIR',
                   help='with the nodes: bag folder of the hardware topics and the rig '
                        'report (default: OUT without .yaml, then _bag)')
    r.add_argument('--no-record', dest='record', action='store_false',
                   help='with the nodes: no recorder (the rig report still goes to --bag)')
    r.add_argument('--timeout', type=float, default=None, metavar='S',
                   help='with the nodes: wall-clock limit (default: from the plan)')
    r.add_argument('--network', action='store_true',
                   help='with the nodes: DDS discovery beyond this host')
    r.add_argument('--allow-degraded', action='store_true',
                   help='exit 0 when the rig report is degraded (the file says so)')
    r.add_argument('--quiet', action='store_true', help="do not echo the nodes' log lines")
    r.add_argument('--overwrite', action='store_true')
    r.add_argument('--json', action='store_true', help='print one JSON object')
    r.set_defaults(_rig=run_frf)


def _add_fit(sub) -> None:
    t = sub.add_parser('fit', help='a lumped pantograph model fitted to a `rig frf` file')
    t.add_argument('measurement', help='file written by `panto rig frf`')
    t.add_argument('-o', '--out', required=True, help='pantograph config to write (YAML)')
    t.add_argument('--masses', type=int, choices=[2, 3], default=2,
                   help='bodies of the chain (default 2)')
    t.add_argument('--contact-stiffness', type=float, default=None,
                   help='panhead-segment contact stiffness (N/m, default 50000, EN 50318)')
    t.add_argument('--starts', type=int, default=12,
                   help='least-squares starts, the best of 4000 random chains (default 12)')
    t.add_argument('--overwrite', action='store_true')
    t.add_argument('--json', action='store_true', help='print one JSON object')
    t.set_defaults(_rig=run_fit)


def pid_defaults() -> tuple[float, float, int]:
    """Default band of ``rig frf``: fmin, fmax (Hz) and points."""
    from panto_ros.physics.rig import pantograph_id as pid
    return pid.DEFAULT_FMIN, pid.DEFAULT_FMAX, pid.DEFAULT_POINTS


def run(args) -> int:
    """Dispatch to the chosen action."""
    return args._rig(args)


# --- fidelity ------------------------------------------------------------------------

def fidelity_models(line_copy: bool = False) -> tuple:
    """Load the fidelity case's pantograph and catenary (and a second catenary)."""
    from panto_ros.config import load_catenary, load_pantograph
    cat = FIDELITY_MODELS['catenary']
    return (load_pantograph(FIDELITY_MODELS['pantograph']), load_catenary(cat),
            load_catenary(cat) if line_copy else None)


def fidelity_run(rig, delay: float, natural_hz: float, predictor: str,
                 seed: int = 0) -> dict:
    """One run of the fidelity case on freshly loaded models (:func:`loop.fidelity_run`)."""
    from panto_ros.physics.rig import loop
    pantograph, catenary, copy = fidelity_models(line_copy=predictor in ('line', 'model'))
    return loop.fidelity_run(pantograph, catenary, rig, delay, natural_hz, predictor,
                             line_copy=copy, seed=seed)


def fidelity_reference() -> dict:
    """Run the pure simulation of the fidelity case (:func:`loop.fidelity_reference`)."""
    from panto_ros.physics.rig import loop
    pantograph, catenary, _ = fidelity_models()
    return loop.fidelity_reference(pantograph, catenary)


def _sweep_one(job):
    rig, delay, natural_hz, predictor, seed = job
    return fidelity_run(rig, delay, natural_hz, predictor, seed=seed)


def _pool_map(jobs):
    """Run fidelity jobs on up to two processes (the machines here have two cores)."""
    import concurrent.futures as cf
    import os
    workers = max(1, min(2, os.cpu_count() or 1, len(jobs)))
    if workers == 1:
        return [_sweep_one(j) for j in jobs]
    with cf.ProcessPoolExecutor(max_workers=workers) as ex:
        return list(ex.map(_sweep_one, jobs))


def fidelity(rig_name: str = 'virtual', delay_ms: float = 5.0, natural_hz: float = 40.0,
             predictor: str | None = None, sweep: bool = False, seed: int = 0) -> dict:
    """Run the fidelity study; return a JSON-ready dict (see the module doc)."""
    from panto_ros.config import load_rig
    from panto_ros.physics.rig import loop
    if not 0.0 <= delay_ms <= 100.0:
        raise ConfigError(f'--delay-ms must be in [0, 100], got {delay_ms:g}')
    if not natural_hz > 0:
        raise ConfigError(f'--natural-hz must be > 0, got {natural_hz:g}')
    rig = load_rig(rig_name)
    kind = predictor or rig.predictor
    if kind == 'none':
        kind = 'line'
    ref = fidelity_reference()
    jobs = [(rig, delay_ms / 1e3, natural_hz, kind, seed),
            (rig, delay_ms / 1e3, natural_hz, 'none', seed)]
    delays = [float(d) for d in range(0, 11)] if sweep else []
    jobs += [(rig, d / 1e3, natural_hz, kind, seed) for d in delays]
    results = _pool_map(jobs)
    comp, unc = results[0], results[1]
    out = {
        'case': {**FIDELITY_MODELS, **loop.FIDELITY_CASE, 'delay_ms': delay_ms,
                 'natural_hz': natural_hz, 'rig': rig.name, 'predictor': kind,
                 'filter_hz': loop.FILTER_HZ, 'seed': seed},
        'reference': ref,
        'compensated': {k: comp[k] for k in KEYS},
        'uncompensated': {k: unc[k] for k in KEYS},
        'errors_pct': {'compensated': loop.errors_pct(comp, ref),
                       'uncompensated': loop.errors_pct(unc, ref)},
        'envelope': {'compensated': comp['would_trip'], 'uncompensated': unc['would_trip']},
    }
    if sweep:
        rows = []
        for d, r in zip(delays, results[2:]):
            err = loop.errors_pct(r, ref)
            rows.append({'delay_ms': d, **{k: r[k] for k in KEYS},
                         **{f'{k}_error_pct': err[k] for k in KEYS}})
        best = None
        for row in rows:
            if abs(row['s_error_pct']) <= 5.0:
                best = row['delay_ms']
            else:
                break
        passing = [row['delay_ms'] for row in rows if abs(row['s_error_pct']) <= 5.0]
        out['sweep'] = {'natural_hz': natural_hz, 'rows': rows,
                        'largest_delay_ms_s_within_5pct': best,
                        'delays_ms_s_within_5pct': passing}
    return out


def _clean(value):
    """NaN and infinities -> None, so the JSON is standard."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def _fmt_row(name: str, v: dict, err: dict | None) -> str:
    text = f'  {name:<14}' + ''.join(f'{v[k]:9.2f}' for k in KEYS)
    if err is not None:
        text += '   ' + ''.join(f'{err[k]:+8.1f}%' for k in KEYS)
    return text


def run_fidelity(args) -> int:
    """``panto rig fidelity``."""
    out = fidelity(args.rig, args.delay_ms, args.natural_hz, args.predictor, args.sweep,
                   args.seed)
    if args.json:
        print(json.dumps(_clean(out), indent=2, sort_keys=True))
        return 0
    c = out['case']
    print(f'rig fidelity: {c["pantograph"]} on {c["catenary"]} at {c["speed_kmh"]:g} km/h; '
          f'actuator delay {c["delay_ms"]:g} ms, {c["natural_hz"]:g} Hz, damping '
          f'{c["damping"]:g}; segment {c["segment_mass"]:g} kg; load-cell noise '
          f'{c["noise_rms"]:g} N rms; predictor {c["predictor"]}; force filtered at '
          f'{c["filter_hz"]:g} Hz over the evaluation window')
    print(f'  {"run":<14}' + ''.join(f'{k:>9}' for k in ('Fm N', 's N', 'max N', 'min N'))
          + '   ' + ''.join(f'{k:>9}' for k in ('Fm', 's', 'max', 'min')))
    print(_fmt_row('reference', out['reference'], None))
    for name in ('compensated', 'uncompensated'):
        print(_fmt_row(name, out[name], out['errors_pct'][name]))
        trip = out['envelope'][name]
        if trip:
            print(f'    (the envelope would have tripped at t={trip["t"]:.3f} s: '
                  f'{trip["reason"]})')
    if 'sweep' in out:
        sw = out['sweep']
        print(f'  compensated, delay sweep at {sw["natural_hz"]:g} Hz:')
        for row in sw['rows']:
            print(f'    {row["delay_ms"]:4.0f} ms  s {row["s"]:7.2f} N '
                  f'({row["s_error_pct"]:+.1f} %)  Fm {row["fm_error_pct"]:+.1f} %  '
                  f'max {row["max_error_pct"]:+.1f} %')
        best = sw['largest_delay_ms_s_within_5pct']
        print('  largest delay with s within 5 %: '
              + (f'{best:g} ms' if best is not None else 'none (fails at 0 ms)'))
    return 0


# --- identify ------------------------------------------------------------------------

def read_record(bag: str, command_topic: str = COMMAND_TOPIC,
                state_topic: str = STATE_TOPIC, joint: str | None = None):
    """Command and position resampled on the state's samples: (u, y, dt)."""
    from panto_ros.bag import BagReader
    from panto_ros.bag.decode import read_joint_state
    from panto_ros.bag.errors import BagError
    try:
        reader = BagReader(bag)
    except (BagError, OSError) as exc:
        raise ConfigError(f'{bag}: cannot open the bag: {exc}') from None
    with reader:
        topics = reader.topics()
        for topic, typ in ((command_topic, 'std_msgs/msg/Float64MultiArray'),
                           (state_topic, 'sensor_msgs/msg/JointState')):
            if topic not in topics:
                raise ConfigError(f'{bag}: no topic {topic!r}; it has '
                                  f'{", ".join(sorted(topics)) or "none"}')
            if topics[topic][0] != typ:
                raise ConfigError(f'{bag}: {topic} is {topics[topic][0]}, not {typ}')
        state = read_joint_state(reader, state_topic)
        names = list(state.get('name') or [])
        if joint is None:
            # A command echo (the joint '<joint>/command') is not a joint of its own.
            from panto_ros.nodes.common import ECHO_SUFFIX
            own = [n for n in names if not n.endswith(ECHO_SUFFIX)]
            if len(names) > 1 and len(own) != 1:
                raise ConfigError(f'{bag}: {state_topic} has joints {names}; name one with '
                                  '--joint')
            col = names.index(own[0]) if len(names) > 1 else 0
        elif joint in names:
            col = names.index(joint)
        else:
            raise ConfigError(f'{bag}: no joint {joint!r} in {state_topic} (has {names})')
        cmd_t, cmd_u = [], []
        for _, log, msg in reader.decoded_messages(command_topic):
            if len(msg.data) < 1:
                continue
            cmd_t.append(log)
            cmd_u.append(float(msg.data[0]))
    t = np.asarray(state['log_time'], dtype=np.int64)
    y = np.asarray(state['position'], dtype=float).reshape(len(t), -1)[:, col]
    if len(t) < 50 or len(cmd_t) < 2:
        raise ConfigError(f'{bag}: {len(t)} state and {len(cmd_t)} command samples: too few '
                          'to identify')
    dt = float(np.median(np.diff(t))) / 1e9
    if not dt > 0:
        raise ConfigError(f'{bag}: the state samples have no time step')
    ct = np.asarray(cmd_t, dtype=np.int64)
    cu = np.asarray(cmd_u, dtype=float)
    # The command acting over [t_k, t_k+1) is the newest one issued before t_k+1.
    t_next = np.append(t[1:], t[-1] + int(round(dt * 1e9)))
    idx = np.searchsorted(ct, t_next, side='left') - 1
    keep = idx >= 0
    if not keep.any():
        raise ConfigError(f'{bag}: no command precedes the state samples')
    first = int(np.argmax(keep))
    return cu[idx[first:]], y[first:], dt


def run_identify(args) -> int:
    """``panto rig identify BAG``."""
    from panto_ros.physics.rig.identify import identify
    u, y, dt = read_record(args.bag, args.command_topic, args.state_topic, args.joint)
    try:
        fit = identify(u, y, dt, max_delay=args.max_delay_ms / 1e3)
    except ValueError as exc:
        raise ConfigError(f'{args.bag}: {exc}') from None
    d = fit.as_dict()
    if args.json:
        print(json.dumps(d, indent=2, sort_keys=True))
        return 0
    print(f'actuator identified from {args.bag} ({fit.samples} samples at '
          f'{1.0 / dt:.0f} Hz):')
    print(f'  delay              {d["delay_ms"]:8.3f} ms')
    print(f'  natural frequency  {fit.natural_hz:8.3f} Hz')
    print(f'  damping            {fit.damping:8.4f}')
    print(f'  fit                {d["fit_percent"]:8.3f} % (rms error '
          f'{fit.rms_error * 1e6:.1f} um of {fit.rms_signal * 1e3:.3f} mm rms motion)')
    print('rig config (actuator section):')
    print(f'  delay: {fit.delay:.5f}\n  natural_frequency: {fit.natural_hz:.3f}\n'
          f'  damping: {fit.damping:.4f}')
    return 0


# --- excite --------------------------------------------------------------------------

def float64_multi_array(values) -> bytes:
    """CDR payload of std_msgs/Float64MultiArray with an empty layout."""
    vals = [float(v) for v in values]
    body = (0).to_bytes(4, 'little') + (0).to_bytes(4, 'little') \
        + len(vals).to_bytes(4, 'little') + b'\x00' * 4 \
        + np.asarray(vals, dtype='<f8').tobytes()
    return b'\x00\x01\x00\x00' + body


def excite_bag(folder, rig, *, signal: str = 'chirp', amplitude: float = 0.003,
               duration: float = 4.0, dt: float = 1e-3, substeps: int = 4,
               overwrite: bool = False, echo: bool = False) -> dict:
    """Drive the virtual rig's actuator with a chirp or steps; write the bag.

    The command for period k is logged at t_k and the state at t_k is what the
    actuator reached before that command (log time = stamp = simulated time). ``echo``:
    the state also has the command echo (the joint '<joint>/command': the command
    applied over the period it ends), as virtual_rig publishes it.
    """
    from panto_ros.bag import BagWriter
    from panto_ros.bag.cdr import joint_state
    from panto_ros.physics.rig import identify as ident
    from panto_ros.physics.rig.actuator import Actuator
    base = 0.0
    if signal == 'chirp':
        u = ident.chirp(dt, duration, amplitude=amplitude, base=base)
    else:
        u = ident.steps(dt, amplitude=amplitude, base=base)
    act = Actuator(rig.actuator, dt / substeps)
    act.reset(base)
    n = u.size
    z = np.empty(n)
    v = np.empty(n)
    for k in range(n):
        z[k], v[k] = act.z, act.v
        act.command(k * dt, float(u[k]))
        for _ in range(substeps):
            act.substep()
    stamps = np.round(np.arange(n) * dt * 1e9).astype(np.int64)
    if echo:
        from panto_ros.nodes.common import echo_joint
        applied = np.concatenate([[base], u[:-1]])
        rows = joint_state(stamps, [JOINT, echo_joint(JOINT)], np.column_stack([z, applied]),
                           np.column_stack([v, np.zeros(n)]), frame_id='rig_base')
    else:
        rows = joint_state(stamps, [JOINT], z, v, frame_id='rig_base')
    with BagWriter(folder, overwrite=overwrite) as w:
        w.add_topic(STATE_TOPIC, 'sensor_msgs/msg/JointState')
        w.add_topic(COMMAND_TOPIC, 'std_msgs/msg/Float64MultiArray')
        for k in range(n):
            t = int(stamps[k])
            w.write(STATE_TOPIC, rows[k].tobytes(), t)
            w.write(COMMAND_TOPIC, float64_multi_array([u[k]]), t)
    return {'samples': n, 'saturated_substeps': act.saturated}


def run_excite(args) -> int:
    """``panto rig excite BAG``."""
    from panto_ros.bag.errors import BagError
    from panto_ros.config import load_rig
    rig = load_rig(args.rig)
    changes = {}
    if args.delay_ms is not None:
        changes['delay'] = args.delay_ms / 1e3
    if args.natural_hz is not None:
        changes['natural_hz'] = args.natural_hz
    if args.damping is not None:
        changes['damping'] = args.damping
    if changes:
        rig = rig.with_actuator(**changes)
    if not 0 < args.amplitude_mm < 1000 * (rig.actuator.stroke[1] - rig.actuator.stroke[0]):
        raise ConfigError(f'--amplitude-mm {args.amplitude_mm:g} does not fit the stroke')
    try:
        info = excite_bag(args.bag, rig, signal=args.signal,
                          amplitude=args.amplitude_mm / 1e3, duration=args.duration,
                          overwrite=args.overwrite)
    except (BagError, FileExistsError) as exc:
        raise ConfigError(str(exc)) from None
    a = rig.actuator
    print(f'wrote {args.bag}: {info["samples"]} samples of a {args.signal} through the '
          f'virtual actuator (delay {a.delay * 1e3:g} ms, {a.natural_hz:g} Hz, damping '
          f'{a.damping:g}); saturated sub-steps: {info["saturated_substeps"]}')
    print(f'identify it with: panto rig identify {args.bag}')
    return 0


# --- frf and fit ---------------------------------------------------------------------

def _writable(path: str, overwrite: bool) -> None:
    import os
    if os.path.exists(path) and not overwrite:
        raise ConfigError(f'{path} exists; pass --overwrite to replace it')


def _dump_yaml(path: str, data: dict, header: str) -> None:
    import yaml
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=99)
    with open(path, 'w', encoding='utf-8') as f:
        f.write(header + text)


def measure_frf(rig_name: str = 'virtual', pantograph: str = 'en50318_reference',
                z0: float = 0.0, fmin: float | None = None, fmax: float | None = None,
                points: int | None = None, max_amplitude: float = 0.02,
                force_share: float = 0.25, seed: int = 0, true_rig: str | None = None):
    """Run ``rig frf`` on the batch virtual rig; return the measurement."""
    from panto_ros.config import load_pantograph, load_rig
    from panto_ros.physics.rig import pantograph_id as pid
    rig = load_rig(rig_name)
    lo, hi, n = pid_defaults()
    try:
        plan = pid.default_plan(z0, fmin or lo, fmax or hi, points or n,
                                max_amplitude=max_amplitude, force_share=force_share)
        plan.check(rig)
    except ValueError as exc:
        raise ConfigError(f'rig frf: {exc}') from None
    model = load_pantograph(pantograph)
    try:
        meas = pid.run_virtual(model, rig, plan, seed=seed,
                               true_rig=load_rig(true_rig) if true_rig else None)
    except pid.FrfAborted as exc:
        raise ConfigError(f'rig frf stopped: {exc}') from None
    meas.info.update({'rig': rig.name, 'virtual_pantograph': str(pantograph), 'seed': seed,
                      'true_rig': true_rig or rig.name,
                      'path': 'batch virtual rig (physics.rig.plant.VirtualRig)'})
    return meas


def run_frf(args) -> int:
    """``panto rig frf OUT.yaml``."""
    if args.hardware != 'batch':
        return run_frf_nodes(args)
    _writable(args.out, args.overwrite)
    meas = measure_frf(args.rig, args.pantograph, args.z0, args.fmin, args.fmax, args.points,
                       args.max_amplitude_mm / 1e3, args.force_share, args.seed,
                       args.true_rig)
    from panto_ros.config import write_frf_measurement
    write_frf_measurement(args.out, meas.as_dict())
    if args.json:
        print(json.dumps(_clean(meas.as_dict()), indent=2, sort_keys=True))
        return 0
    print(f'rig frf: {meas.info["virtual_pantograph"]} on the virtual rig {meas.info["rig"]} '
          f'at z0 = {meas.z0:g} m: static force {meas.static_force:.2f} N; '
          f'{meas.freqs.size} frequencies in {meas.duration:.1f} s of rig time')
    _print_table(meas)
    print(f'wrote {args.out}; fit it with: panto rig fit {args.out} -o PANTOGRAPH.yaml')
    return 0


def frf_request(args):
    """Return the nodes' frf run asked by the options (:class:`run.plan.FrfRequest`)."""
    from pathlib import Path

    from panto_ros.run.plan import FrfRequest
    if args.true_rig:
        raise ConfigError("--true-rig is the batch path's (--hardware batch): virtual_rig "
                          'takes a wrong actuator from its own parameters (docs/rig.md, '
                          '"virtual_rig as the wrong rig")')
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ConfigError(f'--timeout must be a finite number > 0, got {args.timeout!r}')
    lo, hi, n = pid_defaults()
    return FrfRequest(out=Path(args.out), rig=args.rig, hardware=args.hardware,
                      mode=args.mode, rate_hz=args.rate, pantograph=args.pantograph,
                      z0=args.z0, fmin=args.fmin or lo, fmax=args.fmax or hi,
                      points=args.points or n, max_amplitude=args.max_amplitude_mm / 1e3,
                      force_share=args.force_share, seed=args.seed,
                      bag=Path(args.bag) if args.bag else None, record=args.record,
                      overwrite=args.overwrite, network=args.network)


def run_frf_nodes(args) -> int:
    """``panto rig frf OUT.yaml --hardware virtual|external``: rig_bridge's frf task.

    Exit codes as ``panto run --rig``: 0 the measurement written, 3 tripped (parked), 7
    not parked, 4 degraded (the file written, its ``info`` says why) unless
    ``--allow-degraded``, 1 a node died, the run timed out or no file was written, 2 a
    configuration error, 6 the domain busy, 130 / 143 interrupted.
    """
    from pathlib import Path
    import shutil
    import sys
    import tempfile

    from panto_ros.commands.run import print_rig
    from panto_ros.config import read_yaml
    from panto_ros.physics.rig import pantograph_id as pid
    from panto_ros.run import domain, exits, outcome
    from panto_ros.run.plan import plan_frf
    req = frf_request(args)
    workdir = Path(tempfile.mkdtemp(prefix='panto_rig_frf_'))
    try:
        plan = plan_frf(req, workdir)
        where = 'virtual_rig' if req.hardware == 'virtual' else 'the rig hardware (external)'
        print(f'panto rig frf: {plan.mode}, rig_bridge frf task on {where} at '
              f'{req.rate_hz:g} Hz; bag {plan.bag if req.record else "(not recorded)"}',
              flush=True)
        for note in [plan.discovery, *plan.notes]:
            print(f'panto rig frf: {note}', flush=True)

        def echo(line: str) -> None:
            if not args.quiet or '[ERROR]' in line or '[WARN]' in line or 'Traceback' in line:
                print(line, flush=True)

        try:
            result = outcome.run(plan, timeout=args.timeout, echo=echo, allow_degraded=True)
        except domain.DomainBusy as exc:
            print(f'panto rig frf: error: {exc}', file=sys.stderr, flush=True)
            return exits.EXIT_DOMAIN_BUSY
        rep = result.rig_report or {}
        print_rig(plan, result.rig_report)
        frf = rep.get('frf') or {}
        code = result.exit_code
        if code == exits.EXIT_OK and not frf.get('written'):
            why = frf.get('not_written_because') or 'see the rig report'
            print(f'panto rig frf: no measurement written: {why}', file=sys.stderr)
            code = exits.EXIT_FAILED
        if code != exits.EXIT_OK:
            if not frf.get('written'):
                print(f'panto rig frf: no measurement (exit {code}): '
                      f'{frf.get("not_written_because") or "the run did not end cleanly"}',
                      file=sys.stderr)
            return code
        meas = pid.FrfMeasurement.from_dict(read_yaml(req.out), str(req.out))
        if req.hardware == 'virtual':
            # What virtual_rig simulated (the bridge cannot know): panto rig fit compares
            # its natural frequencies with the fitted ones.
            from panto_ros.config import write_frf_measurement
            meas.info.update({'virtual_pantograph': str(req.pantograph), 'seed': req.seed})
            write_frf_measurement(req.out, meas.as_dict())
        if args.json:
            print(json.dumps(_clean(meas.as_dict()), indent=2, sort_keys=True))
        else:
            print(f'rig frf: rig_bridge ({plan.mode}) on {where}, rig {rep.get("rig")}, at '
                  f'z0 = {meas.z0:g} m: static force {meas.static_force:.2f} N; '
                  f'{meas.freqs.size} frequencies in {meas.duration:.1f} s of rig time; '
                  f'parked at {1e3 * rep.get("park_measured_m"):.1f} mm (measured)')
            _print_table(meas)
            print(f'wrote {req.out}; fit it with: panto rig fit {req.out} -o PANTOGRAPH.yaml')
        degraded = rep.get('degraded_reasons') or []
        if degraded and not args.allow_degraded:
            print('panto rig frf: degraded, exit 4 (--allow-degraded to accept it): '
                  + '; '.join(degraded), file=sys.stderr)
            return exits.EXIT_DEGRADED
        return exits.EXIT_OK
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


def _print_table(meas) -> None:
    """Print the measurement per frequency: motion, force, apparent mass, receptance."""
    print(f'  {"Hz":>8} {"|z| mm":>8} {"|F| N":>8} {"|m_app| kg":>11} {"phase deg":>10}'
          f' {"|H| mm/N":>9}  settled')
    for k, f in enumerate(meas.freqs):
        app = meas.apparent_mass[k]
        print(f'  {f:8.3f} {abs(meas.z[k]) * 1e3:8.3f} {abs(meas.force[k]):8.3f} '
              f'{abs(app):11.3f} {math.degrees(np.angle(app)):10.2f} '
              f'{abs(meas.receptance[k]) * 1e3:9.4f}  {"yes" if meas.settled[k] else "no"}')


def fit_measurement(path: str, masses: int = 2, contact_stiffness: float | None = None,
                    starts: int = 12):
    """Read a ``rig frf`` file and fit it; return (measurement, fit)."""
    from panto_ros.config import read_yaml
    from panto_ros.physics.rig import pantograph_id as pid
    try:
        data = read_yaml(path)
    except (OSError, ConfigError) as exc:
        raise ConfigError(f'{path}: cannot read the measurement: {exc}') from None
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: not a `panto rig frf` file (no mapping)')
    try:
        meas = pid.FrfMeasurement.from_dict(data, path)
        fit = pid.fit_lumped(meas, masses, contact_stiffness=contact_stiffness, starts=starts)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return meas, fit


def _truth(meas) -> list | None:
    """Natural frequencies of the virtual rig's pantograph, where the file names one."""
    name = meas.info.get('virtual_pantograph')
    if not name:
        return None
    from panto_ros.config import load_pantograph
    from panto_ros.physics.modes import modal_analysis
    try:
        return [float(f) for f in modal_analysis(load_pantograph(name))[0]]
    except (ConfigError, ValueError, OSError):
        return None


def run_fit(args) -> int:
    """``panto rig fit MEASUREMENT.yaml -o PANTOGRAPH.yaml``."""
    from panto_ros.config import load_pantograph
    _writable(args.out, args.overwrite)
    meas, fit = fit_measurement(args.measurement, args.masses, args.contact_stiffness,
                                args.starts)
    if fit.degenerate:
        raise ConfigError(f'{args.measurement}: the {args.masses}-mass fit is degenerate ('
                          f'{"; ".join(fit.degenerate)}): the response shows fewer '
                          'bodies; fit --masses '
                          f'{args.masses - 1 if args.masses > 2 else 2} (nothing written)')
    d = fit.as_dict()
    res = d['residual']
    source = (f'fitted by panto rig fit from {args.measurement} ({fit.used} of '
              f'{meas.freqs.size} frequencies, {meas.info.get("rig", "rig")} rig, '
              f'contact stiffness {fit.contact_stiffness:g} N/m): residual rms '
              f'{100 * res["rms_log_magnitude"]:.2f} % in magnitude and '
              f'{res["rms_phase_deg"]:.2f} deg in phase of the dynamic stiffness at the '
              f'segment, largest error {100 * res["max_relative_error"]:.2f} %. Static force '
              f'from the {meas.static_force:.2f} N measured at z0 = {meas.z0:g} m. No stroke '
              'ends: a small-amplitude test cannot see them.')
    cfg = fit.config(source, f'{args.masses}-mass lumped model of the pantograph on the rig, '
                             f'natural frequencies '
                             + ', '.join(f'{f:.4g}' for f in fit.natural_hz) + ' Hz')
    _dump_yaml(args.out, cfg, '# Written by `panto rig fit`; give its path to the bridge '
                              "(rig_bridge's pantograph parameter, predictor 'model').\n")
    try:
        load_pantograph(args.out)
    except ConfigError as exc:  # the writer and the loader disagree: say so, do not pass
        raise ConfigError(f'{args.out}: the written config does not load: {exc}') from None
    truth = _truth(meas)
    if truth is not None and len(truth) == len(fit.natural_hz):
        d['virtual_pantograph_natural_frequencies_hz'] = truth
        d['natural_frequency_errors_pct'] = [100.0 * (f - t) / t
                                             for f, t in zip(fit.natural_hz, truth)]
    d['config'] = args.out
    if args.json:
        print(json.dumps(_clean(d), indent=2, sort_keys=True))
        return 0
    print(f'rig fit: {args.masses}-mass chain fitted to {args.measurement} '
          f'({fit.used} frequencies)')
    for key, unit, vals in (('masses', 'kg', fit.masses), ('stiffness', 'N/m', fit.stiffness),
                            ('damping', 'Ns/m', fit.damping)):
        print(f'  {key:<13}' + ' '.join(f'{v:11.4g}' for v in vals) + f'  {unit}')
    print(f'  static force {fit.static_force:11.4f}  N')
    print('  natural frequencies ' + ', '.join(f'{f:.4f}' for f in fit.natural_hz) + ' Hz')
    if 'natural_frequency_errors_pct' in d:
        print("  virtual rig's pantograph: " + ', '.join(f'{f:.4f}' for f in truth) + ' Hz ('
              + ', '.join(f'{e:+.2f} %' for e in d['natural_frequency_errors_pct']) + ')')
    print(f'  residual: rms {100 * res["rms_log_magnitude"]:.2f} % magnitude, '
          f'{res["rms_phase_deg"]:.2f} deg phase; largest {100 * res["max_relative_error"]:.2f} %')
    print(f'wrote {args.out}')
    return 0
