"""``panto simulate``: a batch pantograph-catenary run and its quality report."""

from __future__ import annotations

import csv
import json
import sys
import time

import numpy as np

from panto_ros.config import ConfigError, load_catenary, load_pantograph
from panto_ros.physics import quality
from panto_ros.physics.simulation import simulate


def add_arguments(parser) -> None:
    """Add this command's options."""
    parser.add_argument('--study', default=None, metavar='NAME',
                        help='a shipped study of several pantographs (config/studies/, e.g. '
                             'en50318_pair_300) or its YAML path: sets every option below')
    parser.add_argument('--pantograph', default=None,
                        help='shipped pantograph name or path to a YAML config (required '
                             'without --study)')
    parser.add_argument('--catenary', default='simple',
                        help='shipped catenary name or path (default: simple)')
    parser.add_argument('--speed', type=float, default=None,
                        help='train speed, km/h (required without --study)')
    parser.add_argument('--distance', type=float, default=None,
                        help='distance to run, m (default: the whole line)')
    parser.add_argument('--deviation', default=None, metavar='FILE',
                        help='geometry deviation of the line as built: shipped name '
                             '(config/deviations, e.g. psd_5mm) or YAML path; FE line only')
    parser.add_argument('--seed', type=int, default=None, metavar='N',
                        help="seed of the deviation's random parts (overrides its seed:)")
    parser.add_argument('--dt', type=float, default=1e-3, help='time step, s (default 1e-3)')
    parser.add_argument('--substeps', type=int, default=4,
                        help='Runge-Kutta sub-steps per step for nonlinear models')
    parser.add_argument('--filter', type=float, nargs='?', const=quality.DEFAULT_FILTER_HZ,
                        default=None, metavar='HZ',
                        help='zero-phase low-pass of the force before statistics '
                             f'(HZ defaults to {quality.DEFAULT_FILTER_HZ:g}, as EN 50318)')
    parser.add_argument('--window', type=float, nargs=2, default=None, metavar=('X0', 'X1'),
                        help='evaluate over track positions [X0, X1) m '
                             "(default: the line's evaluation window)")
    parser.add_argument('--profile', choices=['en50367', 'monorail'], default='en50367',
                        help='limits to check')
    parser.add_argument('--pantographs', type=int, default=1, metavar='N',
                        help='number of pantographs on the line (default 1)')
    parser.add_argument('--spacing', type=float, default=200.0, metavar='M',
                        help='distance between consecutive pantographs, m (default 200)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--plot', default=None, metavar='FILE.png',
                        help='plot the contact force against distance (a line with '
                             "overlaps: each wire's force too, the overlaps shaded)")
    parser.add_argument('--output', default=None, metavar='FILE.csv',
                        help='write the time histories as CSV (pantograph 1; for several, '
                             'FILE_2.csv ... for the others); without it a long run '
                             'streams its statistics and keeps no histories')


def format_report(report: quality.QualityReport, title: str) -> str:
    """Return a human-readable quality report."""
    lines = [title,
             f'  samples {report.samples}, distance {report.distance:.1f} m'
             + (f', window {report.window[0]:g}-{report.window[1]:g} m'
                if report.window else '')
             + (f', filtered at {report.filter_hz:g} Hz' if report.filter_hz else ''),
             f'  Fm        {report.fm:9.2f} N',
             f'  s         {report.s:9.2f} N',
             f'  max       {report.max:9.2f} N    stat. max (Fm+3s) {report.stat_max:8.2f} N',
             f'  min       {report.min:9.2f} N    stat. min (Fm-3s) {report.stat_min:8.2f} N',
             f'  off-line rate {100 * report.offline_rate:.3f} % of distance, loss of '
             f'contact {report.loss_of_contact_percent:.3f} % of time, '
             f'{report.loss_events} event(s)']
    for c in report.checks:
        lines.append(f'  [{"PASS" if c["passed"] else "FAIL"}] {c["description"]}: '
                     f'{c["value"]:.2f}')
    return '\n'.join(lines)


#: Runs longer than this many steps stream their statistics unless --output is given.
STREAM_STEPS = 200_000


def _report_dict(report: quality.QualityReport) -> dict:
    out = {k: getattr(report, k) for k in ('fm', 's', 'min', 'max', 'stat_max',
                                           'stat_min', 'offline_rate',
                                           'loss_of_contact_percent', 'samples')}
    out.update(loss_events=report.loss_events, distance=report.distance,
               window=list(report.window) if report.window else None,
               filter_hz=report.filter_hz, checks=report.checks)
    return out


def _wires_dict(result, line, window, filter_hz) -> dict | None:
    """Each contact wire's share and the indices in the overlaps and the open spans.

    For a line with overlaps (two contact wires) and a recorded run; None otherwise.
    """
    if result.wire_forces is None or not result.force.size:
        return None
    ev = result.evaluation_window if window == 'default' else window
    x = result.position
    sel = np.ones(x.size, dtype=bool) if ev is None else (x >= ev[0]) & (x < ev[1])
    total = float(result.force[sel].sum())
    secs = line.geometry().sections
    wires = []
    for i in range(result.wire_forces.shape[1]):
        f = result.wire_forces[sel, i]
        wires.append({'wire': i + 1,
                      'sections': sorted({s['name'] for s in secs if s.get('wire') == i + 1}),
                      'fm': float(f.mean()) if f.size else None,
                      'max': float(f.max()) if f.size else None,
                      'share': float(f.sum() / total) if total > 0 else None,
                      'in_contact_percent': 100.0 * float(np.mean(f > 0)) if f.size else None})
    ovs = line.overlaps(float(x.min()), float(x.max()))
    zones = quality.overlap_zones(result.force, x, ovs, time=result.time,
                                  filter_hz=filter_hz, fs=1.0 / result.dt, window=ev)
    return {'wires': wires, 'overlaps': [[a, b] for a, b in ovs],
            'zones': {k: _report_dict(v) for k, v in zones.items()}}


def _write_csv(path: str, result) -> None:
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        head = ['time_s', 'position_m', 'contact_force_n', 'head_z_m', 'head_v_m_s',
                'wire_z_m', 'wire_v_m_s']
        cols = [result.time, result.position, result.force, result.head_z, result.head_v,
                result.wire_z, result.wire_v]
        if result.wire_forces is not None:   # a line with overlaps: each wire too
            for i in range(result.wire_forces.shape[1]):
                head += [f'wire{i + 1}_force_n', f'wire{i + 1}_z_m']
                cols += [result.wire_forces[:, i], result.wire_heights[:, i]]
        w.writerow(head)
        for row in zip(*cols):
            w.writerow([f'{v:.9g}' for v in row])


STUDY_KEYS = {'description', 'source', 'pantograph', 'catenary', 'set', 'speed',
              'pantographs', 'spacing', 'distance', 'filter', 'window', 'profile', 'dt'}


def apply_study(args) -> None:
    """Fill ``args`` from a study file (pantograph pair studies); raises ConfigError."""
    from pathlib import Path

    from panto_ros import config
    name = args.study
    path = Path(name) if name.endswith(('.yaml', '.yml')) else \
        config.config_dir() / 'studies' / f'{name}.yaml'
    if not path.is_file():
        raise ConfigError(f'study {name!r}: no file {path}')
    data = config.read_yaml(path) or {}
    unknown = sorted(set(data) - STUDY_KEYS)
    if unknown:
        raise ConfigError(f'{path}: unknown key(s) {unknown}')
    for key in ('pantograph', 'catenary', 'speed'):
        if key not in data:
            raise ConfigError(f'{path}: missing required key {key!r}')
    args.pantograph, args.catenary = str(data['pantograph']), str(data['catenary'])
    args.speed = float(data['speed'])
    args.pantographs = int(data.get('pantographs', 1))
    args.spacing = float(data.get('spacing', args.spacing))
    args.distance = float(data['distance']) if 'distance' in data else None
    args.filter = float(data['filter']) if data.get('filter') else None
    args.window = [float(v) for v in data['window']] if data.get('window') else None
    args.profile = str(data.get('profile', args.profile))
    args.dt = float(data.get('dt', args.dt))
    overrides = {}
    for key, value in (data.get('set') or {}).items():
        head, _, rest = str(key).partition('.')
        if head != 'catenary' or not rest:
            raise ConfigError(f'{path}: set: {key!r} must be catenary.<key>')
        overrides[rest] = value
    args.catenary_overrides = overrides


class _Refused(Exception):
    """A run refused before it starts: the reason goes to stderr, the exit code is 2."""


def run(args) -> int:
    """Run the simulation and print the report."""
    try:
        _run(args)
    except _Refused as e:
        print(f'panto simulate: {e}', file=sys.stderr)
        return 2
    return 0


def _run(args) -> None:
    """Simulate, then write and print what was asked for (raises _Refused)."""
    models, line, deviation = _prepare(args)
    n_p = args.pantographs
    speed = args.speed / 3.6
    distance = args.distance if args.distance is not None else line.length
    steps = distance / (speed * args.dt)
    record = bool(args.output) or steps <= STREAM_STEPS
    window = tuple(args.window) if args.window else 'default'
    t0 = time.perf_counter()
    result = simulate(None if n_p > 1 else models[0], line, speed=speed,
                      distance=args.distance, dt=args.dt, substeps=args.substeps,
                      pantographs=models if n_p > 1 else None,
                      spacing=args.spacing if n_p > 1 else 0.0, record=record,
                      filter_hz=args.filter, window=window)
    wall = time.perf_counter() - t0
    results = result.pantographs or [result]
    reports = []
    for r in results:
        rep = r.quality(filter_hz=args.filter, window=window)
        rep.checks = quality.limit_checks(rep, args.speed, args.profile)
        reports.append(rep)
    if args.output:
        _write_csvs(args.output, results)
    wires = _wires_dict(result, line, window, args.filter)
    if args.plot:
        _plot(args, result, line, window, models[0].name)
    title = dict(pantograph=models[0].name, line=line, wall=wall,
                 sim_time=result.simulated_time, deviation=deviation, wires=wires)
    if args.json:
        _print_json(args, reports, **title)
    else:
        _print_text(args, reports, **title)


def _prepare(args):
    """Check the options, load the models; the pantographs, the line, the deviation."""
    args.catenary_overrides = None
    if args.study:
        try:
            apply_study(args)
        except (ConfigError, ValueError, TypeError) as e:
            raise _Refused(e) from e
    if args.pantograph is None or args.speed is None:
        raise _Refused('--pantograph and --speed are required (or --study)')
    if not args.speed > 0:
        raise _Refused('--speed must be > 0 km/h')
    if args.pantographs < 1:
        raise _Refused('--pantographs must be >= 1')
    if args.pantographs > 1 and not args.spacing > 0:
        raise _Refused('--spacing must be > 0 m')
    if args.distance is not None and not args.distance > 0:
        raise _Refused('--distance must be > 0 m')
    models = [load_pantograph(args.pantograph) for _ in range(args.pantographs)]
    if args.seed is not None and args.deviation is None:
        raise _Refused('--seed draws a geometry deviation; give --deviation FILE')
    deviation = {'deviation': args.deviation, 'seed': args.seed} if args.deviation else {}
    return models, _load_line(args, deviation), deviation


def _load_line(args, deviation: dict):
    """Load the line; repeat its spans for a run past its end; check it fits the train."""
    n_p = args.pantographs
    line = load_catenary(args.catenary, args.catenary_overrides, **deviation)
    x0 = (n_p - 1) * args.spacing
    if args.distance is not None and x0 + args.distance > line.length + 1e-9:
        # Past the end of a finite line: the same spans, repeated without end.
        try:
            line = load_catenary(args.catenary,
                                 dict(args.catenary_overrides or {}, **{'line.repeat': True}),
                                 **deviation)
        except ConfigError as e:
            raise _Refused(f'the line {line.name!r} is {line.length:g} m long and cannot be '
                           f'repeated ({e})') from e
        print(f'panto simulate: {args.distance:g} m is past the end of the '
              f'{line.name!r} line; running its spans repeated (line.repeat)',
              file=sys.stderr)
    elif args.distance is None and n_p > 1:
        args.distance = line.length - x0
        if not args.distance > 0:
            raise _Refused(f'{n_p} pantographs {args.spacing:g} m apart do not fit on the '
                           f'{line.length:g} m line')
    if n_p > 1 and not line.multi_contact:
        raise _Refused(f'the {line.name!r} line takes one pantograph '
                       f'(--pantographs needs the FE line or the simple line)')
    return line


def _write_csvs(output: str, results) -> None:
    """Pantograph 1's histories to ``output``, pantograph k's to ``<stem>_k.<ext>``."""
    _write_csv(output, results[0])
    stem, dot, ext = output.rpartition('.')
    for k, r in enumerate(results[1:], start=2):
        _write_csv(f'{stem}_{k}.{ext}' if dot else f'{output}_{k}', r)


def _plot(args, result, line, window, pantograph: str) -> None:
    """Plot the contact force against distance (each wire's too on a line with overlaps)."""
    from panto_ros.analysis import plots
    plots.require_matplotlib('--plot')
    if not result.force.size:
        raise _Refused('--plot needs the histories of a recorded run (give --output, or a '
                       'shorter --distance)')
    from panto_ros.physics.catenary.base import geometry_around
    x = result.position
    geo = geometry_around(line.geometry(), float(x[0]), 0.0, float(x[-1] - x[0]))
    ev = result.evaluation_window if window == 'default' else window
    plots.force_plot(result, geo.as_dict(), args.plot,
                     f'{pantograph} on {line.name} at {args.speed:g} km/h', args.filter, ev)


def _print_json(args, reports, *, pantograph, line, wall, sim_time, deviation,
                wires) -> None:
    """Print the report as one JSON object (each pantograph's under ``pantographs``)."""
    out = _report_dict(reports[0])
    out.update(speed_kmh=args.speed, pantograph=pantograph, catenary=line.name,
               wall_time_s=wall, simulated_time_s=sim_time)
    # Same key order as before for one pantograph.
    order = ['fm', 's', 'min', 'max', 'stat_max', 'stat_min', 'offline_rate',
             'loss_of_contact_percent', 'samples', 'loss_events', 'distance', 'window',
             'filter_hz', 'speed_kmh', 'pantograph', 'catenary', 'checks',
             'wall_time_s', 'simulated_time_s']
    out = {k: out[k] for k in order}
    if deviation:
        out['deviation'] = {'file': str(args.deviation), 'seed': line.deviation.seed}
    if wires is not None:
        out.update(wires)
    if len(reports) > 1:
        out['spacing_m'] = args.spacing
        out['pantographs'] = [
            dict(_report_dict(rep), index=k + 1, offset_m=-k * args.spacing)
            for k, rep in enumerate(reports)]
    print(json.dumps(out, indent=2))


def _print_text(args, reports, *, pantograph, line, wall, sim_time, deviation,
                wires) -> None:
    """Print the report for a reader (each pantograph's after the title)."""
    built = (f' as built ({line.deviation.name}, seed {line.deviation.seed})'
             if deviation else '')
    title = (f'{pantograph} on {line.name}{built} at {args.speed:g} km/h '
             f'({sim_time:.2f} s simulated in {wall:.2f} s)')
    if len(reports) == 1:
        print(format_report(reports[0], title))
        if wires is not None:
            _print_wires(wires)
        return
    print(title)
    for k, rep in enumerate(reports):
        where = 'leading' if k == 0 else f'{k * args.spacing:g} m behind pantograph 1'
        print(format_report(rep, f'pantograph {k + 1} ({where})'))


def _print_wires(wires: dict) -> None:
    """Print each contact wire's share and the indices in the overlaps and open spans."""
    for w in wires['wires']:
        print(f"  wire {w['wire']} ({', '.join(w['sections'])}): "
              f"{100 * (w['share'] or 0):.1f} % of the force, in contact "
              f"{w['in_contact_percent']:.1f} % of the time")
    for name, rep in wires['zones'].items():
        print(f'  {name:8s} Fm {rep["fm"]:7.2f} N, s {rep["s"]:6.2f} N, max '
              f'{rep["max"]:7.2f} N, min {rep["min"]:7.2f} N, loss of contact '
              f'{rep["loss_of_contact_percent"]:.3f} % ({rep["loss_events"]})')
