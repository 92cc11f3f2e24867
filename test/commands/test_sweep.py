"""``panto sweep`` end to end: a small sweep, outputs, a Dask cluster, bad input."""

import csv
import io
import json
from pathlib import Path
import re
import shlex
import sys

import pytest

from panto_ros import cli

SMALL = ['--pantograph', 'monorail', '--catenary', 'monorail_rail', '--speed', '40',
         '--distance', '60', '--param', 'pantograph.masses.1', '--no-progress']


def _rows(path):
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def test_small_sweep_writes_csv_and_png(tmp_path, capsys):
    rc = cli.main(['sweep', *SMALL, '--values', '1,7', '--out', str(tmp_path),
                   '--name', 'small', '--window', 'none', '--profile', 'monorail'])
    assert rc == 0
    rows = _rows(tmp_path / 'small.csv')
    assert [float(r['pantograph.masses.1']) for r in rows] == [1.0, 7.0]
    assert {'fm', 's', 'min', 'max', 'offline_rate'} <= set(rows[0])
    assert float(rows[0]['s']) < float(rows[1]['s'])
    png = (tmp_path / 'small.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n'
    assert 'pantograph.masses.1' in capsys.readouterr().out


def test_range_and_speed_parameter(tmp_path):
    rc = cli.main(['sweep', '--pantograph', 'monorail', '--catenary', 'monorail_rail',
                   '--distance', '50', '--param', 'speed', '--range', '20:60:3',
                   '--out', str(tmp_path), '--name', 'v', '--no-plot', '--no-progress'])
    assert rc == 0
    rows = _rows(tmp_path / 'v.csv')
    assert [float(r['speed']) for r in rows] == [20.0, 40.0, 60.0]
    assert [float(r['speed_kmh']) for r in rows] == [20.0, 40.0, 60.0]


def test_unknown_parameter_is_an_error_before_any_run(tmp_path, capsys):
    rc = cli.main(['sweep', *SMALL[:-3], '--param', 'pantograph.head_mass', '--values', '1,3',
                   '--out', str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert 'unknown parameter' in err and 'head_mass' in err
    assert not list(tmp_path.iterdir())


def test_out_of_range_value_is_an_error_before_any_run(tmp_path, capsys):
    rc = cli.main(['sweep', *SMALL, '--values', '3,-1', '--out', str(tmp_path)])
    assert rc == 2
    assert 'must be > 0' in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize('processes', [
    False,  # in-process worker: the scheduler path, quick
    pytest.param(True, marks=pytest.mark.slow),  # a worker process over TCP
])
def test_dask_cluster_gives_identical_results(tmp_path, processes):
    distributed = pytest.importorskip('distributed')
    args = [*SMALL, '--values', '1,4,7', '--no-plot']
    assert cli.main(['sweep', *args, '--jobs', '1', '--out', str(tmp_path / 'local'),
                     '--name', 'x']) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=processes,
                                  dashboard_address=None) as cluster:
        assert cli.main(['sweep', *args, '--cluster', cluster.scheduler_address,
                         '--out', str(tmp_path / 'dask'), '--name', 'x']) == 0
    _same_table(_rows(tmp_path / 'dask' / 'x.csv'), _rows(tmp_path / 'local' / 'x.csv'))


def _same_table(got, want):
    """Assert two sweep tables are the same: each text cell exactly, each number to 1e-9.

    A Dask worker runs the same code on one BLAS thread, but in its own thread or
    process: a figure may differ from the local run's by round-off over the 5400 steps
    (a few ulps a step, 1e-12); 1e-9 stays far below the points' own differences (s
    apart by 15 %, fm by 1e-6).
    """
    assert len(got) == len(want) and len(want) >= 1
    for g, w in zip(got, want):
        assert g.keys() == w.keys()
        for key, text in w.items():
            try:
                value = float(text)
            except ValueError:
                assert g[key] == text, key  # status, failed checks, empty figures
            else:
                assert float(g[key]) == pytest.approx(value, rel=1e-9, abs=1e-12), key


def test_point_without_samples_is_no_data(tmp_path, capsys):
    # 25 m of the monorail rail end before its evaluation window (30-50 m): nothing to
    # judge, so no figure and no passed check (issue 11: it was NaN and checks_passed)
    rc = cli.main(['sweep', *SMALL[:6], '--distance', '25', *SMALL[8:10], '--values', '1,7',
                   '--out', str(tmp_path), '--name', 'short', '--json', '--no-progress'])
    assert rc == 0
    out = capsys.readouterr()
    assert 'warning: 2 of 2 point(s) have no sample in the evaluation window' in out.err
    data = json.loads(out.out)
    for row in data['rows']:
        assert row['status'] == 'no data' and row['checks_passed'] is False
        assert row['samples'] == 0 and row['fm'] is None and row['s'] is None
        assert [c['name'] for c in row['checks']] == ['no data']
        assert not row['checks'][0]['passed']
    for row in _rows(tmp_path / 'short.csv'):
        assert row['status'] == 'no data' and row['checks_passed'] == 'False'
        assert row['fm'] == '' and row['failed_checks'] == 'no data'
    assert (tmp_path / 'short.png').stat().st_size > 1000


def test_sweep_rows_carry_their_status(tmp_path):
    from panto_ros.analysis import sweep
    rows = [{'value': 1.0, 'speed_kmh': 40.0, 'status': 'no data', 'checks': [
        {'name': 'no data', 'passed': False, 'description': 'no sample in the window'}]}]
    assert 'no data  no sample in the window' in sweep.format_table(rows, 'x')


@pytest.mark.parametrize('argv', [
    ['--param', 'pantograph.masses.-1', '--values', '1,3'],
    ['--param', 'pantograph.masses.1', '--values', '1,3', '--set', 'pantograph.masses.-1=3'],
])
def test_negative_list_index_is_refused(tmp_path, capsys, argv):
    rc = cli.main(['sweep', *SMALL[:-3], *argv, '--out', str(tmp_path), '--no-progress'])
    assert rc == 2
    err = capsys.readouterr().err
    assert 'masses.-1' in err and ('negative' in err or "no element '-1'" in err)
    assert 'Traceback' not in err
    assert not list(tmp_path.iterdir())


def test_readme_example_runs_as_written(tmp_path, monkeypatch):
    readme = (Path(__file__).resolve().parents[2] / 'README.md').read_text(encoding='utf-8')
    blocks = re.findall(r'```\n(panto sweep [^\n]*)\n```', readme)
    assert len(blocks) == 1, blocks
    argv = shlex.split(blocks[0])
    assert '--catenary' in argv
    # the command table shows the same required options
    usage = next(line for line in readme.splitlines() if line.startswith('| `panto sweep'))
    assert '--catenary NAME' in usage
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv[1:]) == 0
    rows = _rows(tmp_path / 'sweep.csv')
    assert [float(r['pantograph.masses.1']) for r in rows] == [1.0, 3.0, 5.0, 7.0]
    assert all(r['status'] == 'ok' for r in rows)
    assert (tmp_path / 'sweep.png').stat().st_size > 1000


class _Tty(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize('tty', [True, False])
def test_progress_bar_only_on_a_terminal(tmp_path, monkeypatch, tty):
    # tqdm with disable=None: drawn on a terminal, silent in logs and pipes
    err = _Tty() if tty else io.StringIO()
    monkeypatch.setattr(sys, 'stderr', err)
    rc = cli.main(['sweep', *SMALL[:-1], '--values', '1', '--no-plot', '--jobs', '1',
                   '--out', str(tmp_path)])
    assert rc == 0
    text = err.getvalue()
    assert ('sweep: 100%' in text and '1/1' in text) is tty
    assert 'panto sweep: 1 runs' in text


def test_seed_sweep_gives_the_spread_against_the_ideal_line(tmp_path, capsys):
    study = tmp_path / 'mc.yaml'
    study.write_text(
        'pantograph: en50318_reference\ncatenary: en50318_reference\n'
        'set: {catenary.spans.number: 3, catenary.evaluation_spans: [1, 2]}\n'
        'speed: 300\ndistance: 70\nparameter: seed\nvalues: [5, 6]\n'
        'deviation: psd_5mm\nwindow: [40, 70]\n')
    rc = cli.main(['sweep', str(study), '--out', str(tmp_path), '--no-plot', '--jobs', '1',
                   '--no-progress'])
    assert rc == 0
    rows = _rows(tmp_path / 'mc.csv')
    assert [r['seed'] for r in rows] == ['5.0', '6.0']
    spread = json.loads((tmp_path / 'mc_spread.json').read_text())
    s = spread['figures']['s']
    assert spread['seeds'] == 2 and s['n'] == 2
    assert s['min'] == pytest.approx(min(float(r['s']) for r in rows), rel=1e-12)
    assert s['ideal'] == pytest.approx(spread['ideal_row']['s'], rel=1e-12)
    assert spread['ideal_row']['value'] is None
    assert all(float(r['s']) != s['ideal'] for r in rows)
    assert 'against the ideal line' in capsys.readouterr().out


def test_seed_sweep_needs_a_deviation(tmp_path, capsys):
    rc = cli.main(['sweep', '--pantograph', 'en50318_reference', '--catenary',
                   'en50318_reference', '--speed', '300', '--param', 'seed', '--values', '1,2',
                   '--out', str(tmp_path), '--no-progress'])
    assert rc == 2
    assert "give the study a 'deviation'" in capsys.readouterr().err


def test_a_seed_whose_line_cannot_be_built_is_counted_not_run(tmp_path):
    # 4.5 mm r.m.s. at 13-30 m bends the contact wire enough between droppers that
    # seeds 4-7 leave a dropper in compression at rest, seeds 0-3 not.
    dev = tmp_path / 'rough.yaml'
    dev.write_text('source: test\nvertical: {psd: {form: power_law, rms: 0.0045, exponent: 0,\n'
                   '  wavelengths: [13, 30], components: 64}}\n')
    study = tmp_path / 'rough_mc.yaml'
    study.write_text(
        'pantograph: en50318_reference\ncatenary: en50318_reference\n'
        'set: {catenary.spans.number: 3, catenary.evaluation_spans: [1, 2]}\n'
        'speed: 300\ndistance: 70\nparameter: seed\nvalues: [3, 4]\n'
        f'deviation: {dev}\nwindow: [40, 70]\n')
    from panto_ros.analysis import sweep as sw
    specs = sw.plan(sw.load_study(study))
    assert [s.value for s in specs if s.infeasible] == [4.0]
    bad = next(s for s in specs if s.infeasible)
    assert 'compression' in bad.infeasible and 'seed 4' in bad.infeasible
    row = sw.run_point(bad)
    assert row['status'] == sw.INFEASIBLE and row['s'] is None
    summary = sw.spread([row], {'s': 30.0})
    assert summary['infeasible'] == 1 and summary['figures']['s']['n'] == 0
