"""The coupled step: the partitioned halves compose to the batch simulator."""

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.simulation import CatenarySide, PantographSide, simulate


def test_halves_replay_batch_exactly():
    panto = load_pantograph('en50318_reference')
    speed = 250 / 3.6
    batch = simulate(panto, load_catenary('simple'), speed=speed, distance=120.0)
    # The message sequence of the HIL loop (docs/hil_protocol.md, "The coupled step").
    side = PantographSide(panto, PenaltyContact(), 1e-3)
    line = CatenarySide(load_catenary('simple'), speed, 1e-3)
    f0 = side.initial_force(0.0)
    z, v = line.start(f0)
    side.start(z, v)
    forces = []
    while not line.finished(120.0):
        f = side.advance(z, v)
        z, v = line.advance(f)
        forces.append(f)
    # Exact: simulate() steps these same two classes in this order, in this process, so
    # every operation is the same; a difference is a step the batch run does otherwise.
    assert np.array_equal(np.array(forces), batch.force)
    assert batch.initial_force == f0


def test_exact_and_rk4_paths_agree():
    panto = load_pantograph('dsa380_three_mass')
    a = simulate(panto, load_catenary('simple'), speed=80.0, distance=200.0, exact=True)
    b = simulate(panto, load_catenary('simple'), speed=80.0, distance=200.0, exact=False,
                 substeps=4)
    assert np.max(np.abs(a.force - b.force)) < 1e-3


def test_reference_pantograph_on_simple_line_is_plausible():
    r = simulate(load_pantograph('en50318_reference'), load_catenary('simple'),
                 speed=300 / 3.6)
    q = r.quality(filter_hz=20.0)
    # The mean settles near the 120 N static uplift; the stiffness variation excites it.
    assert 110 < q.fm < 125
    assert q.s > 1.0
    assert q.samples == pytest.approx(480 / (300 / 3.6) / 1e-3, abs=2)


def test_distance_beyond_line_is_an_error():
    with pytest.raises(ValueError, match='line is 600 m long'):
        simulate(load_pantograph('en50318_reference'), load_catenary('simple'), speed=50.0,
                 distance=700.0)


def test_two_pantographs_halves_replay_batch_exactly():
    # The message sequence of the HIL loop with two pantograph_sim nodes and one
    # catenary node (CatenarySide docstring), by hand, equals simulate(pantographs=...).
    speed, spacing = 250 / 3.6, 200.0
    models = [load_pantograph('en50318_reference') for _ in range(2)]
    cat = load_catenary('en50318_reference', {'line.repeat': True})
    batch = simulate(None, cat, speed=speed, distance=60.0, pantographs=models,
                     spacing=spacing)
    sides = [PantographSide(m, PenaltyContact(), 1e-3) for m in models]
    line = CatenarySide(load_catenary('en50318_reference', {'line.repeat': True}), speed,
                        1e-3, x0=spacing, offsets=[0.0, -spacing])
    assert line.n_contacts == 2 and list(line.positions) == [200.0, 0.0]
    wires = line.start_multi([s.initial_force(0.0) for s in sides])
    for s, (z, v) in zip(sides, wires):
        s.start(z, v)
    forces = []
    while not line.finished(60.0):
        f = [s.advance(z, v) for s, (z, v) in zip(sides, wires)]
        wires = line.advance_multi(f)
        forces.append(f)
    forces = np.array(forces)
    assert [r.force.size for r in batch.pantographs] == [forces.shape[0]] * 2
    # exact: the same classes, the same order, this process (as above)
    assert np.array_equal(forces[:, 0], batch.pantographs[0].force)
    assert np.array_equal(forces[:, 1], batch.pantographs[1].force)
    assert np.allclose(batch.pantographs[1].position + spacing, batch.position)
    with pytest.raises(ValueError, match='1 contact force'):
        line.advance_multi([120.0])


def test_streamed_report_equals_the_batch_report(monkeypatch):
    from panto_ros.physics import simulation
    monkeypatch.setattr(simulation._Stream, 'BLOCK', 2500)   # many block boundaries
    panto = load_pantograph('en50318_reference')
    kw = dict(speed=250 / 3.6, distance=1000.0)
    line = {'line.repeat': True}
    full = simulate(panto, load_catenary('simple', line), **kw)
    for fhz, rel in ((None, 1e-9), (20.0, 1e-6)):
        want = full.quality(filter_hz=fhz)
        got = simulate(panto, load_catenary('simple', line), record=False, filter_hz=fhz,
                       **kw)
        assert got.force.size == 0
        q = got.quality(filter_hz=fhz)
        assert q.samples == want.samples
        for key in ('fm', 's', 'min', 'max'):
            assert getattr(q, key) == pytest.approx(getattr(want, key), rel=rel), key
        assert got.simulated_time == pytest.approx(full.simulated_time)
        with pytest.raises(ValueError, match='streamed run'):
            got.quality(filter_hz=5.0)


def test_long_streamed_run_stays_bounded_in_memory(monkeypatch):
    # A shorter proxy of bench_fem.py's long run (tracemalloc slows the loop ~15x): the
    # memory a streamed run takes does not grow with its distance.
    import tracemalloc

    from panto_ros.physics import simulation
    monkeypatch.setattr(simulation._Stream, 'BLOCK', 2000)
    panto = load_pantograph('en50318_reference')
    line = load_catenary('simple', {'line.repeat': True})
    peaks = {}
    for km in (1, 4):
        tracemalloc.start()
        r = simulate(panto, line, speed=300 / 3.6, distance=km * 1000.0, record=False,
                     filter_hz=20.0)
        peaks[km] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        q = r.quality(filter_hz=20.0)
        assert q.samples == pytest.approx(km * 1000.0 / (300 / 3.6) / 1e-3 - 720, abs=2)
    # 48 000 samples of 7 columns recorded would be 2.7 MB more for the 4 km run.
    assert peaks[4] < peaks[1] + 0.3e6
    assert peaks[4] < 3e6


def test_cli_two_pantographs_json(capsys):
    import json

    from panto_ros.cli import main
    assert main(['simulate', '--pantograph', 'en50318_reference', '--speed', '250',
                 '--pantographs', '2', '--spacing', '120', '--json']) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc['spacing_m'] == 120.0
    lead, trail = doc['pantographs']
    assert (lead['index'], trail['index']) == (1, 2) and trail['offset_m'] == -120.0
    assert lead['fm'] == doc['fm'] and lead['s'] == doc['s']
    assert trail['samples'] == pytest.approx(lead['samples'], abs=3) and lead['samples'] > 0
    assert main(['simulate', '--pantograph', 'en50318_reference', '--speed', '250',
                 '--pantographs', '2', '--spacing', '0']) == 2
    assert '--spacing must be > 0' in capsys.readouterr().err
    assert main(['simulate', '--pantograph', 'en50318_reference', '--speed', '250',
                 '--catenary', 'monorail_rail', '--pantographs', '4', '--spacing', '100']) == 2
    assert 'do not fit on the 300 m line' in capsys.readouterr().err


def test_cli_runs_past_the_end_of_a_finite_line(capsys):
    import json

    from panto_ros.cli import main
    assert main(['simulate', '--pantograph', 'en50318_reference', '--speed', '300',
                 '--distance', '3000', '--json']) == 0
    io = capsys.readouterr()
    assert 'running its spans repeated' in io.err
    doc = json.loads(io.out)
    assert doc['simulated_time_s'] == pytest.approx(3000 / (300 / 3.6), abs=1e-3)
    assert doc['window'][0] == 60.0 and doc['window'][1] > 3000.0


def test_cli_study_of_two_pantographs(capsys, tmp_path):
    import json

    from panto_ros.cli import main
    study = tmp_path / 'pair.yaml'
    study.write_text('pantograph: en50318_reference\ncatenary: simple\n'
                     'set: {catenary.line.repeat: true}\nspeed: 250\npantographs: 2\n'
                     'spacing: 100\ndistance: 400\nfilter: 20\nwindow: [150, 350]\n')
    assert main(['simulate', '--study', str(study), '--json']) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [p['index'] for p in doc['pantographs']] == [1, 2]
    assert doc['window'] == [150.0, 350.0] and doc['filter_hz'] == 20.0
    assert all(p['samples'] > 2800 for p in doc['pantographs'])
    study.write_text('pantograph: en50318_reference\ncatenary: simple\nspeed: 250\n'
                     'spaceing: 100\n')
    assert main(['simulate', '--study', str(study)]) == 2
    assert "unknown key(s) ['spaceing']" in capsys.readouterr().err


def test_shipped_pair_study_reads():
    import argparse

    from panto_ros.commands import simulate as cmd
    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    args = parser.parse_args(['--study', 'en50318_pair_300'])
    cmd.apply_study(args)
    assert (args.pantographs, args.spacing, args.speed) == (2, 200.0, 300.0)
    assert args.catenary == 'en50318_reference'
    assert args.catenary_overrides == {'line.repeat': True}
