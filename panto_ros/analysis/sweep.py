"""Parameter studies on the batch simulator: one parameter over a list of values.

A study names a pantograph and a catenary config, a train speed, and the parameter to
vary: ``pantograph.<key>`` or ``catenary.<key>`` (the dotted override keys of
:mod:`panto_ros.config`), ``speed`` (km/h), or ``seed``: the seed of the study's
geometry deviation, a Monte Carlo study of the line as built, run against the ideal
line (:func:`spread`). Every point is built before any run starts, so a bad parameter or
value is an error naming it and nothing half-runs. The runs go to a process pool or a
Dask scheduler, with the same results to the last bit. The study file: docs/studies.md.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
import csv
from dataclasses import asdict, dataclass, field
import math
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from panto_ros import config
from panto_ros.physics.catenary.deviation import InfeasibleDeviation
from panto_ros.physics.params import ConfigError

BLAS_ENV = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')
SPEED = 'speed'
SEED = 'seed'
STUDY_KEYS = {'pantograph', 'catenary', 'speed', 'distance', 'parameter', 'values',
              'range', 'filter', 'window', 'profile', 'set', 'dt', 'substeps',
              'description', 'source', 'name', 'deviation', 'seed'}
#: Figures whose spread over the seeds a seed study reports.
SPREAD = ('fm', 's', 'max', 'min', 'stat_max', 'stat_min', 'offline_rate',
          'loss_of_contact_percent', 'loss_events')
#: table columns, in order
COLUMNS = ('value', 'speed_kmh', 'fm', 's', 'min', 'max', 'stat_max', 'stat_min',
           'offline_rate', 'loss_of_contact_percent', 'loss_events', 'samples',
           'distance', 'dominant_hz', 'fm_limit_low', 'fm_limit_high', 'checks_passed',
           'failed_checks', 'status')
#: figures of a point, None (empty in the CSV, null in JSON) when it has no samples
FIGURES = ('fm', 's', 'min', 'max', 'stat_max', 'stat_min', 'offline_rate',
           'loss_of_contact_percent', 'distance', 'dominant_hz')
#: figures of the overlaps and of the open spans, for a line with overlaps (columns
#: ``overlap_fm`` ... ``open_loss_events`` after the others)
ZONE_FIGURES = ('fm', 's', 'min', 'max', 'stat_min', 'stat_max', 'loss_of_contact_percent',
                'loss_events', 'distance')
#: ``status`` of a point with no sample inside the evaluation window
NO_DATA = 'no data'
#: ``status`` of a seed whose drawn deviation the FE line cannot build (left out of the
#: spread and counted)
INFEASIBLE = 'infeasible'


@dataclass
class Study:
    """One parameter study."""

    pantograph: str
    catenary: str
    parameter: str
    values: list[float]
    speed: float | None = None  # km/h
    distance: float | None = None
    filter_hz: float | None = 20.0
    window: Any = 'default'
    profile: str = 'en50367'
    fixed: dict[str, Any] = field(default_factory=dict)
    dt: float = 1e-3
    substeps: int = 4
    name: str = 'sweep'
    deviation: str | None = None
    seed: int | None = None


@dataclass
class RunSpec:
    """Everything one worker needs for one point (plain data, picklable)."""

    index: int
    value: float
    pantograph: str
    catenary: str
    pantograph_overrides: dict
    catenary_overrides: dict
    speed_kmh: float
    distance: float | None
    filter_hz: float | None
    window: Any
    profile: str
    dt: float
    substeps: int
    deviation: str | None = None
    seed: int | None = None
    infeasible: str | None = None   # why the seed's line cannot be built


def parse_values(text: str) -> list[float]:
    """Parse ``1,3,5,7`` into floats."""
    out = []
    for part in text.split(','):
        part = part.strip()
        if not part:
            continue
        try:
            out.append(float(part))
        except ValueError:
            raise ConfigError(f'sweep values: {part!r} is not a number') from None
    if not out:
        raise ConfigError('sweep values: no values given')
    return out


def parse_range(spec) -> list[float]:
    """Parse ``start:stop:count`` (stop included, evenly spaced) into floats."""
    parts = spec.split(':') if isinstance(spec, str) else list(spec)
    if len(parts) != 3:
        raise ConfigError(f'sweep range {spec!r}: expected start:stop:count')
    try:
        start, stop = float(parts[0]), float(parts[1])
        count_f = float(parts[2])
    except (TypeError, ValueError):
        raise ConfigError(f'sweep range {spec!r}: start, stop and count must be numbers'
                          ) from None
    if count_f != int(count_f) or count_f < 1:
        raise ConfigError(f'sweep range {spec!r}: count must be a whole number >= 1')
    count = int(count_f)
    if count == 1:
        return [start]
    return [float(v) for v in np.linspace(start, stop, count)]


def parse_window(value) -> Any:
    """Return 'default', None or an (a, b) tuple from a study or CLI value."""
    if value is None or value == 'none' or value == 'all':
        return None
    if value == 'default':
        return 'default'
    if isinstance(value, str):
        parts = value.split(':')
        if len(parts) != 2:
            raise ConfigError(f'window {value!r}: expected A:B (m), default or none')
        value = parts
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f'window {value!r}: expected two numbers (m)') from None
    if not b > a:
        raise ConfigError(f'window {value!r}: the end must lie beyond the start')
    return (a, b)


def load_study(path: str | os.PathLike) -> Study:
    """Read a study file (docs/studies.md); errors name the file and key."""
    path = Path(path)
    if not path.is_file():
        shipped = config.config_dir() / 'studies' / f'{path}.yaml'
        if shipped.is_file():
            path = shipped
        else:
            raise ConfigError(f'{path}: no such study file (shipped: {available_studies()})')
    data = config.read_yaml(path)
    where = str(path)
    if not isinstance(data, dict):
        raise ConfigError(f'{where}: a study file is a mapping')
    unknown = sorted(set(data) - STUDY_KEYS)
    if unknown:
        raise ConfigError(f'{where}: unknown key(s) {unknown}; known: {sorted(STUDY_KEYS)}')
    for key in ('pantograph', 'catenary', 'parameter'):
        if not isinstance(data.get(key), str):
            raise ConfigError(f'{where}: {key!r} must be given as a string')
    if ('values' in data) == ('range' in data):
        raise ConfigError(f"{where}: give exactly one of 'values' and 'range'")
    if 'values' in data:
        raw = data['values']
        if not isinstance(raw, list) or not raw or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw):
            raise ConfigError(f"{where}: 'values' must be a list of numbers")
        values = [float(v) for v in raw]
    else:
        values = parse_range(data['range'])
    fixed = data.get('set') or {}
    if not isinstance(fixed, dict):
        raise ConfigError(f"{where}: 'set' must map parameter names to values")
    try:
        return Study(
            pantograph=data['pantograph'], catenary=data['catenary'],
            parameter=data['parameter'], values=values,
            speed=_opt_float(data.get('speed'), 'speed'),
            distance=_opt_float(data.get('distance'), 'distance'),
            filter_hz=_opt_float(data.get('filter', 20.0), 'filter'),
            window=parse_window(data.get('window', 'default')),
            profile=str(data.get('profile', 'en50367')), fixed=dict(fixed),
            dt=float(data.get('dt', 1e-3)), substeps=int(data.get('substeps', 4)),
            name=str(data.get('name') or path.stem),
            deviation=_opt_str(data.get('deviation'), 'deviation'),
            seed=_opt_seed(data.get('seed')))
    except ConfigError as exc:
        raise ConfigError(f'{where}: {exc}') from None


def available_studies() -> list[str]:
    """Names of the shipped study files."""
    folder = config.config_dir() / 'studies'
    return sorted(p.stem for p in folder.glob('*.yaml')) if folder.is_dir() else []


def _opt_float(value, key):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f'{key!r} must be a number, got {value!r}')
    return float(value)


def _opt_str(value, key):
    if value is None:
        return None
    if not isinstance(value, str):
        raise ConfigError(f'{key!r} must be a name or path, got {value!r}')
    return value


def _opt_seed(value):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ConfigError(f"'seed' must be a whole number >= 0, got {value!r}")
    return value


def _split_target(name: str) -> tuple[str, str]:
    if name in (SPEED, SEED):
        return name, ''
    head, _, key = name.partition('.')
    if head not in ('pantograph', 'catenary') or not key:
        raise ConfigError(f'sweep parameter {name!r}: expected speed, pantograph.<key> or '
                          f'catenary.<key> (for example pantograph.masses.1)')
    for part in key.split('.'):
        if part.lstrip('-').isdigit() and int(part) < 0:
            raise ConfigError(f'sweep parameter {name!r}: list index {part} is negative; '
                              f'indices count from 0 (e.g. pantograph.masses.0)')
    return head, key


def _lookup(raw: dict, key: str):
    node: Any = raw.get('parameters', {})
    for part in key.split('.'):
        if isinstance(node, list):
            try:
                node = node[int(part)]
            except (ValueError, IndexError):
                return None
        elif isinstance(node, dict):
            node = node.get(part)
        else:
            return None
    return node


def _typed(raw_cfg: dict, key: str, value: float):
    """Keep integer parameters integers (``n_spans: 10`` swept as 8, 12)."""
    current = _lookup(raw_cfg, key)
    if isinstance(current, int) and not isinstance(current, bool):
        if value != int(value):
            raise ConfigError(f'parameter {key!r} is an integer; got {value!r}')
        return int(value)
    return float(value)


def plan(study: Study) -> list[RunSpec]:
    """Build and check every point of ``study``; raise before anything runs."""
    from panto_ros.physics.simulation import simulate  # noqa: F401 - import errors early
    target, key = _check_study(study)
    raw = {'pantograph': config.load_raw('pantographs', study.pantograph),
           'catenary': config.load_raw('catenaries', study.catenary)}
    fixed = _fixed_overrides(study, raw)
    if target != SPEED and study.speed is None:
        raise ConfigError('a train speed (km/h) is needed when the parameter is not speed')
    specs = [_plan_point(study, i, value, target, key, raw, fixed)
             for i, value in enumerate(study.values)]
    if target == SEED and all(s.infeasible for s in specs):
        raise ConfigError(f'no seed of {study.deviation} gives a line the FE model can build '
                          f'(the first: {specs[0].infeasible})')
    return specs


def _check_study(study: Study) -> tuple[str, str]:
    """Check the study's own settings; return the swept parameter's (target, key)."""
    if study.profile not in ('en50367', 'monorail'):
        raise ConfigError(f'limit profile {study.profile!r}: known en50367, monorail')
    if study.filter_hz is not None and not 0 < study.filter_hz < 0.5 / study.dt:
        raise ConfigError(f'filter {study.filter_hz} Hz must lie between 0 and Nyquist '
                          f'({0.5 / study.dt:g} Hz)')
    if not study.dt > 0 or study.substeps < 1:
        raise ConfigError('dt must be > 0 and substeps >= 1')
    if not study.values:
        raise ConfigError('the study has no values')
    target, key = _split_target(study.parameter)
    if target == SEED and study.deviation is None:
        raise ConfigError("a sweep over 'seed' draws a geometry deviation: give the study "
                          "a 'deviation' (a file of config/deviations, or --deviation)")
    if target == SEED and study.seed is not None:
        raise ConfigError("the parameter is 'seed': a fixed 'seed' as well is ambiguous")
    if study.seed is not None and study.deviation is None:
        raise ConfigError("'seed' draws a geometry deviation: give a 'deviation' too")
    return target, key


def _fixed_overrides(study: Study, raw: dict) -> dict:
    """Return the study's ``set`` values as overrides per target, integers kept."""
    fixed = {'pantograph': {}, 'catenary': {}}
    for name, value in study.fixed.items():
        t, k = _split_target(str(name))
        if t in (SPEED, SEED):
            raise ConfigError(f"{t!r} is set with its own option, not in 'set'")
        # --set gives numbers as floats: keep integer parameters integers
        fixed[t][k] = _typed(raw[t], k, value) if isinstance(value, float) else value
    return fixed


def _plan_point(study: Study, i: int, value, target: str, key: str, raw: dict,
                fixed: dict) -> RunSpec:
    """Build and check point ``i`` (the parameter at ``value``) of ``study``."""
    if not math.isfinite(value):
        raise ConfigError(f'sweep value {value!r} is not finite')
    over = {'pantograph': dict(fixed['pantograph']), 'catenary': dict(fixed['catenary'])}
    speed = study.speed
    seed = study.seed
    if target == SPEED:
        speed = value
    elif target == SEED:
        if value != int(value) or value < 0:
            raise ConfigError(f'seed {value!r}: seeds are whole numbers >= 0')
        seed = int(value)
    else:
        over[target][key] = _typed(raw[target], key, value)
    if speed is None or not speed > 0:
        raise ConfigError(f'train speed must be > 0 km/h, got {speed!r}')
    what = f'{study.parameter} = {value:g}'
    line, infeasible = _point_line(study, what, over, seed, target)
    if study.distance is not None:
        if not study.distance > 0:
            raise ConfigError(f'distance must be > 0 m, got {study.distance!r}')
        if study.distance > line.length + 1e-9:
            raise ConfigError(f'sweep point {what}: the line is {line.length:g} m long; '
                              f'cannot run {study.distance:g} m')
    return RunSpec(
        index=i, value=float(value), pantograph=study.pantograph,
        catenary=study.catenary, pantograph_overrides=over['pantograph'],
        catenary_overrides=over['catenary'], speed_kmh=float(speed),
        distance=study.distance, filter_hz=study.filter_hz, window=study.window,
        profile=study.profile, dt=study.dt, substeps=study.substeps,
        deviation=study.deviation, seed=seed, infeasible=infeasible)


def _point_line(study: Study, what: str, over: dict, seed, target: str):
    """Load a point's models; return (its line, why its deviation is infeasible or None).

    An infeasible draw of a seed sweep is a property of that draw: counted, not run.
    """
    infeasible = None
    try:
        config.load_pantograph(study.pantograph, over['pantograph'])
        line = config.load_catenary(study.catenary, over['catenary'],
                                    **_deviation_kw(study.deviation, seed))
    except InfeasibleDeviation as exc:
        if target != SEED:
            raise ConfigError(f'sweep point {what}: {exc}') from None
        infeasible = str(exc)
        line = config.load_catenary(study.catenary, over['catenary'])
    except (ConfigError, ValueError) as exc:
        raise ConfigError(f'sweep point {what}: {exc}') from None
    return line, infeasible


def _deviation_kw(deviation, seed) -> dict:
    return {'deviation': deviation, 'seed': seed} if deviation is not None else {}


def ideal_spec(specs: list[RunSpec]) -> RunSpec:
    """Return the run of a seed study's line as designed (no deviation), indexed last."""
    from dataclasses import replace
    return replace(specs[0], index=len(specs), value=math.nan, deviation=None, seed=None,
                   infeasible=None)


def spread(rows: list[dict], ideal: dict) -> dict:
    """Return the spread of each figure of ``SPREAD`` over the seeds, against the ideal.

    Per figure: the ideal line's value, the seeds' count, mean, standard deviation
    (n - 1), min, 5/50/95 percentiles and max, and the share of seeds above the ideal.
    Seeds without samples are left out (counted in ``no_data``), and so are seeds whose
    line cannot be built (``infeasible``): the spread is then over the buildable draws.
    """
    ok = [r for r in rows if r.get('status') == 'ok']
    bad = [r for r in rows if r.get('status') == INFEASIBLE]
    out = {'seeds': len(rows), 'no_data': len(rows) - len(ok) - len(bad),
           'infeasible': len(bad), 'infeasible_seeds': [int(r['value']) for r in bad],
           'figures': {}}
    for key in SPREAD:
        v = np.array([float(r[key]) for r in ok], dtype=float)
        ref = ideal.get(key)
        fig = {'ideal': None if ref is None else float(ref), 'n': int(v.size)}
        if v.size:
            fig.update(mean=float(v.mean()), std=float(v.std(ddof=1)) if v.size > 1 else 0.0,
                       min=float(v.min()), p5=float(np.percentile(v, 5)),
                       p50=float(np.percentile(v, 50)), p95=float(np.percentile(v, 95)),
                       max=float(v.max()))
            if ref is not None:
                fig['above_ideal'] = float(np.mean(v > ref))
        out['figures'][key] = fig
    return out


def format_spread(summary: dict) -> str:
    """Human-readable table of :func:`spread`."""
    lines = [f'spread over {summary["seeds"]} seeds ({summary["no_data"]} without data, '
             f'{summary["infeasible"]} infeasible) against the ideal line:',
             f'{"":>24} {"ideal":>9} {"mean":>9} {"std":>8} {"min":>9} {"p5":>9} '
             f'{"p50":>9} {"p95":>9} {"max":>9} {"> ideal":>8}']
    for key, f in summary['figures'].items():
        if not f['n']:
            continue
        ideal = f'{f["ideal"]:9.3f}' if f['ideal'] is not None else f'{"-":>9}'
        above = f'{100 * f["above_ideal"]:7.0f}%' if 'above_ideal' in f else f'{"-":>8}'
        lines.append(f'{key:>24} {ideal} {f["mean"]:9.3f} {f["std"]:8.3f} {f["min"]:9.3f} '
                     f'{f["p5"]:9.3f} {f["p50"]:9.3f} {f["p95"]:9.3f} {f["max"]:9.3f} '
                     f'{above}')
    return '\n'.join(lines)


def pin_blas() -> None:
    """Limit BLAS/OpenMP pools to one thread in this process (worker initializer)."""
    for name in BLAS_ENV:
        os.environ[name] = '1'
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl is in the venv
        pass


def run_point(spec: RunSpec) -> dict:
    """Simulate one point and return its table row (the worker function)."""
    pin_blas()
    if spec.infeasible:
        return _infeasible_row(spec)
    from panto_ros.physics import quality
    from panto_ros.physics.simulation import simulate
    panto = config.load_pantograph(spec.pantograph, spec.pantograph_overrides)
    line = config.load_catenary(spec.catenary, spec.catenary_overrides,
                                **_deviation_kw(spec.deviation, spec.seed))
    result = simulate(panto, line, speed=spec.speed_kmh / 3.6, distance=spec.distance,
                      dt=spec.dt, substeps=spec.substeps)
    report = result.quality(spec.filter_hz, spec.window)
    window = result.evaluation_window if spec.window == 'default' else spec.window
    lo, hi = quality.en50367_mean_limits(spec.speed_kmh)
    row = {'index': spec.index, 'value': spec.value, 'speed_kmh': spec.speed_kmh,
           'loss_events': report.loss_events, 'samples': report.samples,
           'fm_limit_low': lo, 'fm_limit_high': hi}
    if report.samples == 0:
        return _no_data_row(row, result, window)
    _add_figures(row, spec, report, result, window)
    if result.wire_forces is not None:   # a line with overlaps: the indices in them
        x = result.position
        zones = quality.overlap_zones(result.force, x,
                                      line.overlaps(float(x.min()), float(x.max())),
                                      time=result.time, filter_hz=spec.filter_hz,
                                      fs=1.0 / spec.dt, window=window)
        for zone, rep in zones.items():
            row.update({f'{zone}_{k}': getattr(rep, k) for k in ZONE_FIGURES})
    return row


def _infeasible_row(spec: RunSpec) -> dict:
    """Return the row of a draw the FE model cannot build: no figures, its reason."""
    row = {'index': spec.index, 'value': spec.value, 'speed_kmh': spec.speed_kmh,
           'loss_events': None, 'samples': 0, 'fm_limit_low': None,
           'fm_limit_high': None, 'checks_passed': False, 'failed_checks': INFEASIBLE,
           'status': INFEASIBLE,
           'checks': [{'name': INFEASIBLE, 'passed': False,
                       'description': spec.infeasible}]}
    row.update({k: None for k in FIGURES})
    return row


def _no_data_row(row: dict, result, window) -> dict:
    """Complete the row of a run with no sample to judge: no figures, no check passes.

    E.g. a run shorter than the line's evaluation window.
    """
    where = 'the whole run' if window is None else f'{window[0]:g}-{window[1]:g} m'
    run_m = float(result.position[-1] - result.position[0]) if result.position.size else 0.0
    why = f'no sample in the evaluation window ({where}) of a {run_m:.1f} m run'
    row.update({k: None for k in FIGURES})
    row.update(checks_passed=False, failed_checks=NO_DATA, status=NO_DATA,
               checks=[{'name': NO_DATA, 'passed': False, 'description': why}])
    return row


def _add_figures(row: dict, spec: RunSpec, report, result, window) -> None:
    """Add the run's figures, its dominant frequency and its limit checks to ``row``."""
    from panto_ros.analysis import stream
    from panto_ros.physics import quality
    checks = quality.limit_checks(report, spec.speed_kmh, spec.profile)
    force = result.force
    if window is not None:
        force = force[(result.position >= window[0]) & (result.position < window[1])]
    welch = stream.WelchSpectrum(1.0 / spec.dt)
    welch.add(force)
    dominant = stream.dominant_frequency(*welch.result())
    row.update({'fm': report.fm, 's': report.s, 'min': report.min, 'max': report.max,
                'stat_max': report.stat_max, 'stat_min': report.stat_min,
                'offline_rate': report.offline_rate,
                'loss_of_contact_percent': report.loss_of_contact_percent,
                'distance': report.distance, 'dominant_hz': dominant,
                'checks_passed': all(c['passed'] for c in checks),
                'failed_checks': ' '.join(c['name'] for c in checks if not c['passed']),
                'checks': checks, 'status': 'ok'})


def run(specs: list[RunSpec], *, jobs: int | None = None, cluster: str | None = None,
        progress: Callable[[int], None] | None = None) -> list[dict]:
    """Run every point (process pool, or the Dask scheduler at ``cluster``), in order."""
    rows: list[dict | None] = [None] * len(specs)
    if cluster:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError:
            raise ConfigError('--cluster needs Dask: pip install "dask[distributed]"'
                              ) from None
        try:
            client = Client(cluster, timeout='10s')
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f'cannot reach the Dask scheduler at {cluster}: {exc}') from None
        with client:
            futures = client.map(run_point, specs, pure=False)
            for fut in dask_completed(futures):
                row = fut.result()
                rows[row['index']] = row
                if progress:
                    progress(1)
        return rows  # type: ignore[return-value]
    jobs = jobs or os.cpu_count() or 1
    jobs = max(1, min(jobs, len(specs)))
    if jobs == 1:
        for spec in specs:
            rows[spec.index] = run_point(spec)
            if progress:
                progress(1)
        return rows  # type: ignore[return-value]
    saved = {k: os.environ.get(k) for k in BLAS_ENV}
    for k in BLAS_ENV:  # inherited by workers started after this point
        os.environ[k] = '1'
    try:
        with ProcessPoolExecutor(max_workers=jobs, initializer=pin_blas) as pool:
            futures = [pool.submit(run_point, s) for s in specs]
            for fut in as_completed(futures):
                row = fut.result()
                rows[row['index']] = row
                if progress:
                    progress(1)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return rows  # type: ignore[return-value]


def write_csv(rows: list[dict], path: str | os.PathLike, parameter: str) -> None:
    """Write the table, one row per point, the swept value first."""
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        zones = [f'{z}_{k}' for z in ('overlap', 'open') for k in ZONE_FIGURES
                 if any(f'{z}_{k}' in r for r in rows)]
        w.writerow([parameter] + list(COLUMNS[1:]) + zones)
        for row in rows:
            w.writerow([_cell(row[c]) for c in COLUMNS] + [_cell(row.get(c)) for c in zones])


def _cell(v):
    if v is None:
        return ''
    if isinstance(v, float):
        return repr(v)
    return v


def axis_label(parameter: str) -> str:
    """Axis label of a swept parameter, with its SI unit where known."""
    units = {'masses': 'kg', 'stiffness': 'N/m', 'damping': 'Ns/m', 'static_force': 'N',
             'k0': 'N/m', 'span': 'm', 'presag': 'm', 'wire_tension': 'N',
             'wire_mass': 'kg/m'}
    if parameter == SPEED:
        return 'train speed (km/h)'
    if parameter == SEED:
        return 'seed of the geometry deviation'
    parts = parameter.split('.')
    for p in parts[1:]:
        if p in units:
            return f'{parameter} ({units[p]})'
    return parameter


def plot(rows: list[dict], path: str | os.PathLike, study: Study,
         ideal: dict | None = None) -> None:
    """Plot Fm, s, min, max and off-line rate against the parameter (PNG).

    A seed study (``ideal``: the ideal line's row) plots the seeds as points and the
    ideal line's figures as dashed lines.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    x = np.array([r['value'] for r in rows])
    get = lambda k: np.array([np.nan if r[k] is None else r[k] for r in rows],  # noqa: E731
                             dtype=float)
    mk = 'o' if study.parameter == SEED else 'o-'
    fig, axes = plt.subplots(5, 1, figsize=(7, 11), sharex=True)
    _mark_no_data(axes, rows)
    _plot_mean(axes[0], x, get, mk, study, rows)
    _plot_spread(axes[1:4], x, get, mk, study)
    axes[4].plot(x, 100 * get('offline_rate'), mk)
    axes[4].set_ylabel('off-line rate (%)')
    axes[4].set_xlabel(axis_label(study.parameter))
    speed = '' if study.parameter == SPEED else f', {study.speed:g} km/h'
    filt = f'{study.filter_hz:g} Hz low-pass' if study.filter_hz else 'unfiltered'
    built = f' as built ({study.deviation})' if study.deviation else ''
    fig.suptitle(f'{study.name}: {study.pantograph} on {study.catenary}{built}{speed} '
                 f'({filt})', fontsize=10)
    if ideal is not None and ideal.get('status') == 'ok':
        for a, key in zip(axes, ('fm', 's', 'min', 'max', 'offline_rate')):
            scale = 100.0 if key == 'offline_rate' else 1.0
            a.axhline(scale * ideal[key], color='k', ls='--', lw=1.0, label='ideal line')
            a.legend(fontsize=8)
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mark_no_data(axes, rows: list[dict]) -> None:
    """Mark the points that gave no data with a dotted line on every panel."""
    empty = [r['value'] for r in rows if r.get('status') == NO_DATA]
    for a in axes:
        for v in empty:
            a.axvline(v, color='0.6', ls=':', lw=1.0)
    for v in empty:
        axes[0].annotate(NO_DATA, (v, 0.5), xycoords=('data', 'axes fraction'), rotation=90,
                         ha='right', va='center', fontsize=8, color='0.4')


def _plot_mean(ax, x, get, mk: str, study: Study, rows: list[dict]) -> None:
    """Plot Fm with the profile's limits (EN 50367's band, or the monorail optimum)."""
    ax.plot(x, get('fm'), mk, label='Fm')
    if study.profile == 'en50367':
        v = np.array([r['speed_kmh'] for r in rows])
        if study.parameter == SPEED:
            vv = np.linspace(x.min(), x.max(), 200)
            ax.plot(vv, 0.00097 * vv ** 2 + 70, 'r--', label='EN 50367 max')
            ax.plot(vv, 0.00047 * vv ** 2 + 60, 'r:', label='EN 50367 min')
        else:
            ax.plot(x, get('fm_limit_high'), 'r--', label=f'EN 50367 max ({v[0]:g} km/h)')
            ax.plot(x, get('fm_limit_low'), 'r:', label=f'EN 50367 min ({v[0]:g} km/h)')
    else:
        ax.axhspan(49.0, 69.0, color='g', alpha=0.1, label='optimum 59 +/- 10 N')
    ax.set_ylabel('Fm (N)')
    ax.legend(fontsize=8)


def _plot_spread(axes, x, get, mk: str, study: Study) -> None:
    """Plot s, min and max (with Fm -/+ 3 s) on three panels, with the profile's limits."""
    ax_s, ax_min, ax_max = axes
    ax_s.plot(x, get('s'), mk)
    if study.profile == 'en50367':
        ax_s.plot(x, 0.3 * get('fm'), 'r--', label='0.3 Fm')
        ax_s.legend(fontsize=8)
    ax_s.set_ylabel('s (N)')
    ax_min.plot(x, get('min'), mk, label='min')
    ax_min.plot(x, get('stat_min'), 's--', label='Fm - 3 s')
    ax_max.plot(x, get('max'), mk, label='max')
    ax_max.plot(x, get('stat_max'), 's--', label='Fm + 3 s')
    if study.profile == 'monorail':
        ax_min.axhline(44.0, color='r', ls='--', label='44 N')
        ax_max.axhline(79.0, color='r', ls='--', label='79 N')
    ax_min.set_ylabel('min (N)')
    ax_max.set_ylabel('max (N)')
    ax_min.legend(fontsize=8)
    ax_max.legend(fontsize=8)


def format_table(rows: list[dict], parameter: str) -> str:
    """Human-readable table of the results."""
    head = (f'{parameter:>22} {"v km/h":>7} {"Fm N":>8} {"s N":>8} {"min N":>8} '
            f'{"max N":>8} {"offline %":>9} {"f dom Hz":>8}  checks')
    lines = [head]
    for r in rows:
        if r.get('status') in (NO_DATA, INFEASIBLE):
            lines.append(f'{r["value"]:>22g} {r["speed_kmh"]:>7g} {r["status"]:>8}  '
                         f'{r["checks"][0]["description"]}')
            continue
        ok = 'pass' if r['checks_passed'] else f'FAIL {r["failed_checks"]}'
        lines.append(f'{r["value"]:>22g} {r["speed_kmh"]:>7g} {r["fm"]:>8.3f} {r["s"]:>8.3f} '
                     f'{r["min"]:>8.3f} {r["max"]:>8.3f} {100 * r["offline_rate"]:>9.3f} '
                     f'{r["dominant_hz"]:>8.2f}  {ok}')
        for zone in ('overlap', 'open'):
            if r.get(f'{zone}_fm') is not None:
                lines.append(f'{"  " + zone:>22} {"":>7} {r[zone + "_fm"]:>8.3f} '
                             f'{r[zone + "_s"]:>8.3f} {r[zone + "_min"]:>8.3f} '
                             f'{r[zone + "_max"]:>8.3f}  loss of contact '
                             f'{r[zone + "_loss_of_contact_percent"]:.3f} % of time, '
                             f'{r[zone + "_loss_events"]} event(s)')
    return '\n'.join(lines)


def study_dict(study: Study) -> dict:
    """Return the JSON form of a study."""
    out = asdict(study)
    if isinstance(out['window'], tuple):
        out['window'] = list(out['window'])
    return out
