"""``panto sweep``: parameter studies on the batch simulator, in parallel.

Either a study file (``config/studies/NAME.yaml`` or a path) or options; options given
on the command line override the file's entries. Writes ``NAME.csv`` and ``NAME.png``
into ``--out`` and prints the table. A sweep over ``seed`` (a Monte Carlo study of a
geometry deviation, ``--deviation``) also runs the ideal line and writes the spread of
each figure against it to ``NAME_spread.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import sys
import time

from tqdm import tqdm

from panto_ros.analysis import sweep as sw
from panto_ros.analysis.plots import require_matplotlib
from panto_ros.physics.params import ConfigError


def add_arguments(parser) -> None:
    """Register the options of ``panto sweep``."""
    parser.add_argument('study', nargs='?',
                        help='study file: shipped name (config/studies) or YAML path')
    parser.add_argument('--pantograph', help='pantograph config (name or path)')
    parser.add_argument('--catenary', help='catenary config (name or path)')
    parser.add_argument('--speed', type=float, help='train speed (km/h)')
    parser.add_argument('--distance', type=float, help='distance to run (m); default whole line')
    parser.add_argument('--param', dest='parameter',
                        help='parameter to vary: speed, seed (of --deviation), '
                             'pantograph.KEY or catenary.KEY (dotted config keys, e.g. '
                             'pantograph.masses.1)')
    parser.add_argument('--deviation', metavar='FILE',
                        help='geometry deviation of the line as built (config/deviations '
                             'name or YAML path); sweep its seeds with --param seed')
    parser.add_argument('--seed', type=int, help='fixed seed of --deviation for every run')
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--values', help='comma-separated values, e.g. 1,3,5,7 (SI units; '
                                        'speed in km/h)')
    group.add_argument('--range', dest='range_', metavar='START:STOP:COUNT',
                       help='evenly spaced values, stop included, e.g. 1:7:4')
    parser.add_argument('--set', action='append', default=[], metavar='PARAM=VALUE',
                        help='fixed override for every run (repeatable)')
    parser.add_argument('--filter', type=float, dest='filter_hz',
                        help='low-pass cut-off for the statistics (Hz); default 20')
    parser.add_argument('--no-filter', action='store_true', help='statistics unfiltered')
    parser.add_argument('--window', help="evaluation window A:B (m), 'default' (the line's) "
                                         "or 'none'")
    parser.add_argument('--profile', choices=('en50367', 'monorail'), help='limit checks')
    parser.add_argument('--dt', type=float, help='time step (s)')
    parser.add_argument('--jobs', '-j', type=int, help='worker processes (default: all cores)')
    parser.add_argument('--cluster', metavar='ADDRESS',
                        help='run on this Dask distributed scheduler (tcp://host:8786)')
    parser.add_argument('--out', default='.', help='output folder for NAME.csv and NAME.png')
    parser.add_argument('--name', help='output name (default: the study file name or "sweep")')
    parser.add_argument('--no-plot', action='store_true', help='skip the PNG')
    parser.add_argument('--json', action='store_true', help='print the rows as JSON')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f'--set: {text!r} is not a number') from None


def build_study(args) -> sw.Study:
    """Merge the study file (if any) with the command-line options."""
    if args.study:
        study = sw.load_study(args.study)
    else:
        missing = [o for o, v in (('--pantograph', args.pantograph),
                                  ('--catenary', args.catenary),
                                  ('--param', args.parameter)) if not v]
        if not (args.values or args.range_):
            missing.append('--values or --range')
        if missing:
            raise ConfigError(f'without a study file, give {", ".join(missing)}')
        study = sw.Study(pantograph=args.pantograph, catenary=args.catenary,
                         parameter=args.parameter, values=[])
    for attr in ('pantograph', 'catenary', 'parameter', 'speed', 'distance', 'profile',
                 'dt', 'name', 'deviation', 'seed'):
        value = getattr(args, attr)
        if value is not None:
            setattr(study, attr, value)
    if args.values:
        study.values = sw.parse_values(args.values)
    elif args.range_:
        study.values = sw.parse_range(args.range_)
    if args.no_filter:
        study.filter_hz = None
    elif args.filter_hz is not None:
        study.filter_hz = args.filter_hz
    if args.window is not None:
        study.window = sw.parse_window(args.window)
    for item in args.set:
        key, sep, value = item.partition('=')
        if not sep:
            raise ConfigError(f'--set {item!r}: expected PARAM=VALUE')
        study.fixed[key.strip()] = _number(value)
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError('--jobs must be >= 1')
    return study


def run(args) -> int:
    """Run the study and write its table and plot."""
    study = build_study(args)
    specs = sw.plan(study)  # every point checked before any run starts
    if not args.no_plot:
        require_matplotlib('the sweep plot (or --no-plot)')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    where = f'Dask scheduler {args.cluster}' if args.cluster else \
        f'{min(args.jobs or sw.os.cpu_count() or 1, len(specs))} process(es)'
    seeds = study.parameter == sw.SEED
    runs = specs + [sw.ideal_spec(specs)] if seeds else specs
    print(f'panto sweep: {len(runs)} runs of {study.parameter}'
          + (' (and the ideal line)' if seeds else '') + f' on {where}', file=sys.stderr)
    t0 = time.perf_counter()
    # disable=None: drawn only on a terminal, so logs and pipes stay clean
    with tqdm(total=len(runs), desc='sweep', unit='run', file=sys.stderr,
              disable=True if args.no_progress else None) as bar:
        rows = sw.run(runs, jobs=args.jobs, cluster=args.cluster, progress=bar.update)
    wall = time.perf_counter() - t0
    print(f'panto sweep: {len(runs)} runs in {wall:.1f} s', file=sys.stderr)
    ideal = rows.pop() if seeds else None
    summary = sw.spread(rows, ideal) if seeds else None
    empty = [r['value'] for r in rows if r['status'] == sw.NO_DATA]
    if empty:
        print(f'panto sweep: warning: {len(empty)} of {len(rows)} point(s) have no sample in '
              f'the evaluation window ({", ".join(f"{v:g}" for v in empty)}): marked '
              f'"{sw.NO_DATA}", checks not passed; run a longer --distance or choose '
              f'--window', file=sys.stderr)
    bad = [r for r in rows if r['status'] == sw.INFEASIBLE]
    if bad:
        which = ', '.join(f'{r["value"]:g}' for r in bad)
        print(f'panto sweep: warning: {len(bad)} of {len(rows)} seed(s) draw a line the FE '
              f'model cannot build ({which}): '
              f'marked "{sw.INFEASIBLE}" and left out of the spread; the first: '
              f'{bad[0]["checks"][0]["description"]}', file=sys.stderr)
    csv_path = out / f'{study.name}.csv'
    sw.write_csv(rows, csv_path, study.parameter)
    written = [str(csv_path)]
    if not args.no_plot:
        png = out / f'{study.name}.png'
        sw.plot(rows, png, study, ideal)
        written.append(str(png))
    if summary is not None:
        summary['ideal_row'] = _clean(ideal)
        summary['wall_time_s'] = wall
        spread_path = out / f'{study.name}_spread.json'
        spread_path.write_text(json.dumps(summary, indent=2) + '\n', encoding='utf-8')
        written.append(str(spread_path))
    if args.json:
        clean = [_clean(r) for r in rows]
        doc = {'study': sw.study_dict(study), 'rows': clean}
        if summary is not None:
            doc['spread'] = summary
        print(json.dumps(doc, indent=2))
    else:
        print(sw.format_table(rows, study.parameter))
        if summary is not None:
            print(sw.format_spread(summary))
    print('wrote ' + ', '.join(written), file=sys.stderr)
    return 0


def _clean(row: dict) -> dict:
    """Return a row for JSON: no pool index, no NaN (the ideal line's value is null)."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in row.items() if k != 'index'}
