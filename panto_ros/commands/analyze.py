"""``panto analyze BAG``: current-collection quality and report figures from a bag.

Reads a rosbag2 bag folder or a bare ``.mcap`` in one streaming pass (memory does not
grow with the bag): the contact force (WrenchStamped, force.z) is placed on the track
with the odometry or a given ``--speed``, filtered and reduced to the physics core's
indices with the limit checks; ``--plot DIR`` writes the report figures. Damaged chunks
are skipped and the loss reported (docs/bags.md); a rig run's bag whose bridge tripped
gets the verdict 'tripped'. Exit status (the README's command table): 0; 1 a failed
limit with ``--fail-on-limits``; 2 bad input; 3 data lost with ``--strict``; 4 the rig
tripped; 7 it tripped and did NOT park. A trip is reported before the rest.
"""

from __future__ import annotations

import json
import math
import sys

from tqdm import tqdm

from panto_ros.analysis import verdict
from panto_ros.analysis.analyze import Options, Topics, analyze_bag
from panto_ros.analysis.plots import require_matplotlib
from panto_ros.analysis.sweep import parse_window
from panto_ros.physics import quality

#: Exit status of ``--strict`` when the bag has damaged regions.
EXIT_DAMAGED = 3
#: The bag's rig run tripped (rig/status): it is no measurement of the line.
EXIT_TRIPPED = 4
#: The rig tripped and its park was not confirmed: the actuator position is unknown.
EXIT_NOT_PARKED = 7


def add_arguments(parser) -> None:
    """Register the options of ``panto analyze``."""
    parser.add_argument('bag', help='rosbag2 bag folder or .mcap file')
    parser.add_argument('--force-topic', default='contact_force',
                        help='geometry_msgs/WrenchStamped contact force (default: %(default)s)')
    parser.add_argument('--odometry-topic', default='train/odometry',
                        help='nav_msgs/Odometry train position (default: %(default)s)')
    parser.add_argument('--panhead-topic', default='panhead/state',
                        help='sensor_msgs/JointState panhead, for the plot (default: '
                             '%(default)s; joint "panhead"/"head", else the last joint)')
    parser.add_argument('--geometry-topic', default='line/geometry',
                        help='latched std_msgs/String JSON with supports, droppers and '
                             'the evaluation window (default: %(default)s)')
    parser.add_argument('--speed', type=float,
                        help='train speed (km/h) when the bag has no odometry (overrides it)')
    parser.add_argument('--start-position', type=float, default=0.0,
                        help='track position (m) of the first force sample with --speed')
    parser.add_argument('--catenary',
                        help='catenary config (name or path) for supports, droppers and the '
                             'evaluation window when the bag has no line geometry')
    parser.add_argument('--filter', type=float, dest='filter_hz',
                        default=quality.DEFAULT_FILTER_HZ,
                        help='low-pass cut-off for the statistics (Hz, default %(default)g)')
    parser.add_argument('--no-filter', action='store_true', help='statistics unfiltered')
    parser.add_argument('--window', default='default',
                        help="evaluation window A:B (m), 'default' (from the line geometry "
                             "or --catenary; else the whole record) or 'none'")
    parser.add_argument('--profile', choices=('en50367', 'monorail'), default='en50367',
                        help='limit checks (default: %(default)s)')
    parser.add_argument('--offline-threshold', type=float, default=0.0,
                        help='force (N) at or below which a sample is off-line (default 0)')
    parser.add_argument('--json', action='store_true', help='print the report as JSON')
    parser.add_argument('--plot', metavar='DIR', help='write PNG figures into DIR')
    parser.add_argument('--fail-on-limits', action='store_true',
                        help='exit with status 1 when a limit check fails')
    parser.add_argument('--strict', action='store_true',
                        help=f'exit with status {EXIT_DAMAGED} when the bag has any damaged '
                             f'region (failed CRC, lost messages); without it the loss is '
                             f'a warning in the report')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    parser.add_argument('--pantograph', type=int, metavar='N',
                        help='pantograph N of a run of several (its pantograph_N/ topics); '
                             'default: every pantograph the bag holds, one report each')


def _fmt(v, unit='', digits=2):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return 'n/a'
    return f'{v:.{digits}f}{unit}'


def _figure_lines(r, info: dict) -> list[str]:
    """Return the report's figures: the indices, the spectrum, gaps, overlap zones."""
    lines = ['', f'  Fm                 {_fmt(r.fm, " N")}']
    lines.append(f'  s                  {_fmt(r.s, " N")}')
    lines.append(f'  max / min          {_fmt(r.max, " N")} / {_fmt(r.min, " N")}')
    lines.append(f'  Fm + 3s / Fm - 3s  {_fmt(r.stat_max, " N")} / {_fmt(r.stat_min, " N")}')
    lines.append(f'  off-line rate      {_fmt(100 * r.offline_rate, " %", 3)} of the distance')
    lines.append(f'  loss of contact    {_fmt(r.loss_of_contact_percent, " %", 3)} of the '
                 f'time, {r.loss_events} events')
    lines.append(f'  dominant frequency {_fmt(info["dominant_frequency_hz"], " Hz", 2)} '
                 f'(resolution {_fmt(info["spectrum_resolution_hz"], " Hz", 3)})')
    if info['gaps']:
        lines.append(f'  note: {info["gaps"]} gaps in the force stamps (> 1.5 sample periods)')
    for zone, z in (info.get('zones') or {}).items():   # a line with overlaps
        lines.append(f'  {zone + " spans" if zone == "open" else "in the overlaps":18s} '
                     f'Fm {_fmt(z["fm"], " N")}, s {_fmt(z["s"], " N")}, max '
                     f'{_fmt(z["max"], " N")}, min {_fmt(z["min"], " N")}, loss of contact '
                     f'{_fmt(z["loss_of_contact_percent"], " %", 3)} ({z["loss_events"]} '
                     f'events, {z["samples"]} samples)')
    return lines


def _check_lines(checks: list[dict], integ: dict | None) -> list[str]:
    """Return the report's limit checks and the bag's integrity."""
    lines = ['', '  limit checks:']
    for c in checks:
        lim = c['limit']
        lim = f'[{lim[0]:g}, {lim[1]:g}]' if isinstance(lim, list) else _fmt(lim)
        lines.append(f'    {"pass" if c["passed"] else "FAIL"}  {c["description"]}: '
                     f'{_fmt(c["value"])} (limit {lim})')
    if not checks:
        lines.append('    none (no samples in the window)')
    if integ is not None:
        if integ['intact']:
            lines.append('  integrity: no damage found by the CRC and framing checks')
        else:
            lost = integ['messages_lost']
            force = integ['force_messages_lost']
            lines.append(f'  integrity: DAMAGED, {len(integ["damaged_regions"])} regions, '
                         f'{"an unknown number of" if lost is None else lost} messages lost '
                         f'({integ["damaged_chunks"]} chunks skipped; force messages lost: '
                         f'{"unknown" if force is None else force})')
    return lines


def format_report(result) -> str:
    """Human-readable report."""
    r = result.report
    info = result.info
    w = r.window
    lines = [f'bag: {info["bag"]}']
    t = info['topics']
    lines.append(f'  force {t["force"]} ({info["samples_total"]} samples, '
                 f'{_fmt(info["sample_rate_hz"], " Hz", 1)}); position from '
                 f'{t["odometry"] or "the given speed"}; line geometry: '
                 f'{t["geometry"] or "none"}')
    lines.append(f'  window: {f"{w[0]:g} - {w[1]:g} m" if w else "whole record"} '
                 f'({info["window_source"]}); filter: {info["filter"]}')
    lines.append(f'  speed {_fmt(info["speed_kmh"], " km/h", 1)}; {r.samples} samples over '
                 f'{_fmt(r.distance, " m", 1)}, {_fmt(r.duration, " s", 2)}')
    lines += _figure_lines(r, info)
    lines += _check_lines(result.checks, info.get('integrity'))
    runs = info.get('runs')
    if runs is not None and runs['more_than_one_run']:
        lines.append('  runs: MORE THAN ONE RUN in this bag: ' + '; '.join(runs['reasons']))
    if info.get('verdict'):
        lines += verdict.report_lines(info)
    for note in info.get('warnings', []):
        lines.append(f'  warning: {note}')
    return '\n'.join(lines)


def run(args) -> int:
    """Analyse the bag and print (and plot) the report."""
    from panto_ros.bag import BagError
    window = parse_window(args.window)
    if args.speed is not None and not args.speed > 0:
        print('panto analyze: --speed must be > 0 km/h', file=sys.stderr)
        return 2
    if args.plot:
        require_matplotlib('--plot')
    catenary = None
    if args.catenary:
        from panto_ros.config import load_catenary
        catenary = load_catenary(args.catenary)
    opts = Options(filter_hz=None if args.no_filter else args.filter_hz, window=window,
                   profile=args.profile, speed_kmh=args.speed,
                   start_position=args.start_position,
                   offline_threshold=args.offline_threshold, plots=bool(args.plot))
    try:
        which = _pantographs(args)
    except BagError as exc:
        print(f'panto analyze: error: {exc}', file=sys.stderr)
        return 2
    results = []
    for index, prefix in which:
        result = _analyze_pantograph(args, opts, catenary, index, prefix)
        if result is None:
            return 2
        if args.plot:
            from panto_ros.analysis import plots
            out_dir = args.plot if len(which) == 1 else f'{args.plot}/pantograph_{index}'
            written = plots.write_all(result.plot_data, out_dir)
            result.info['plots'] = written
            print('wrote ' + ', '.join(written), file=sys.stderr)
        results.append((index, result))
    _print_results(args, results)
    return _exit_code(args, results)


def _analyze_pantograph(args, opts: Options, catenary, index, prefix: str):
    """Analyse one pantograph's topics (``prefix``); None after printing a bad bag's error."""
    from panto_ros.bag import BagError
    topics = Topics(force=_under(prefix, args.force_topic, 'contact_force'),
                    odometry=_under(prefix, args.odometry_topic, 'train/odometry'),
                    head=_under(prefix, args.panhead_topic, 'panhead/state'),
                    geometry=args.geometry_topic)
    # disable=None: drawn only on a terminal, so logs and pipes stay clean
    bar = tqdm(desc='analyze' if index is None else f'analyze pantograph {index}',
               unit='msg', unit_scale=True, file=sys.stderr,
               disable=True if args.no_progress else None)

    def set_total(n, bar=bar):
        bar.total = n
        bar.refresh()

    try:
        with bar:
            result = analyze_bag(args.bag, opts, topics, catenary=catenary,
                                 progress=bar.update, total=set_total)
    except BagError as exc:
        print(f'panto analyze: error: {exc}', file=sys.stderr)
        return None
    except ValueError as exc:
        print(f'panto analyze: error: {args.bag}: {exc}', file=sys.stderr)
        return None
    for note in result.info.get('warnings', []):
        print(f'panto analyze: warning: {note}', file=sys.stderr)
    return result


def _print_results(args, results: list) -> None:
    """Print the report of each pantograph (and the run's verdict), or their JSON."""
    if args.json:
        if len(results) == 1:
            print(json.dumps(_finite(results[0][1].as_dict()), indent=2,
                             default=_json_default))
        else:
            parts = [dict(r.as_dict(), index=i) for i, r in results]
            out = {'pantographs': parts, **verdict.combine([r.info for _, r in results])}
            out['notes'] = out.pop('run_notes')
            print(json.dumps(_finite(out), indent=2, default=_json_default))
    elif len(results) == 1:
        print(format_report(results[0][1]))
    else:
        for i, r in results:
            print(f'pantograph {i}:')
            print(format_report(r))
        run = verdict.combine([r.info for _, r in results])
        print(f'run verdict: {run["verdict"].upper()} ({run["run_notes"][-1]})')


def _exit_code(args, results: list) -> int:
    """Return the exit status: a trip first, then a damaged bag, then a failed limit."""
    rigs = [r.info['rig'] for _, r in results if (r.info.get('rig') or {}).get('tripped')]
    if rigs:
        worst = next((g for g in rigs if g.get('park') == verdict.NOT_PARKED), rigs[0])
        code = EXIT_NOT_PARKED if worst.get('park') == verdict.NOT_PARKED else EXIT_TRIPPED
        print(f'panto analyze: {verdict.rig_text(worst)}: exit {code}', file=sys.stderr)
        return code
    if args.strict and not all(r.info['integrity']['intact'] for _, r in results):
        print(f'panto analyze: --strict: {args.bag} is damaged (see the warnings); exit '
              f'{EXIT_DAMAGED}', file=sys.stderr)
        return EXIT_DAMAGED
    if args.fail_on_limits and not all(c['passed'] for _, r in results for c in r.checks):
        return 1
    return 0


def _under(prefix: str, given: str, default: str) -> str:
    """Return a topic of pantograph ``prefix``: a default name under it, a given one as is."""
    return f'{prefix}/{default}' if prefix and given == default else given


def _pantographs(args) -> list[tuple[int | None, str]]:
    """Return (index, topic prefix) of each pantograph to analyse.

    One pantograph (index None, no prefix) unless the bag holds a run of several
    (``/pantograph_i/contact_force``, no ``contact_force`` of its own) or ``--pantograph``
    names one; given ``--force-topic`` and friends are taken as they are.
    """
    import re

    from panto_ros.bag import BagError
    from panto_ros.bag.reader import BagReader
    if args.pantograph is not None:
        if args.pantograph < 1:
            raise BagError(f'--pantograph {args.pantograph}: pantographs count from 1')
        return [(args.pantograph, f'pantograph_{args.pantograph}')]
    if args.force_topic != 'contact_force':
        return [(None, '')]
    with BagReader(args.bag) as reader:
        names = set(reader.topics())
    if {'contact_force', '/contact_force'} & names:
        return [(None, '')]
    found = sorted(int(m.group(1)) for n in names
                   if (m := re.fullmatch(r'/?pantograph_(\d+)/contact_force', n)))
    if not found:
        return [(None, '')]  # analyze_bag names the missing topic
    return [(i, f'pantograph_{i}') for i in found]


def _finite(obj):
    """Replace NaN and infinities (not JSON) by None."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _json_default(obj):
    try:
        import numpy as np
        if isinstance(obj, np.generic):
            return obj.item()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f'not JSON serialisable: {type(obj).__name__}')
