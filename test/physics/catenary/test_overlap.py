"""Tension sections joined by overlaps: two contact wires under the panhead (overlap.py)."""

import math

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.catenary.base import geometry_around
from panto_ros.physics.catenary.overlap import OverlapLine
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.integrate import LinearStepper, PantographStepper
from panto_ros.physics.params import ConfigError
from panto_ros.physics.simulation import CatenarySide, simulate

#: A small line for fast runs: 30 m spans, 1 m elements (a 15 Hz band), 7 spans a section.
SMALL = {'spans': {'number': 7, 'length': 30.0},
         'droppers.positions': [3.0, 9.0, 15.0, 21.0, 27.0],
         'mesh': {'element_length': 1.0, 'band': 15.0},
         'evaluation_spans': [1, 10]}
HEIGHTS = {'outgoing': [0.0, 0.0, 0.15, 0.5], 'incoming': [0.5, 0.15, 0.0, 0.0]}
SPEED = 250 / 3.6


def small_line(b_tension=15_000.0, **line):
    """Two sections A (20 kN contact wire) and B (``b_tension``), a 3-span overlap."""
    spec = {'repeat': False,
            'sections': [{'name': 'A'},
                         {'name': 'B', 'contact_wire': {'tension': b_tension}}],
            'overlap': {'spans': 3, 'heights': HEIGHTS}}
    spec.update(line)
    return load_catenary('en50318_overlap', dict(SMALL, line=spec))


@pytest.fixture(scope='module')
def panto():
    return load_pantograph('en50318_reference')


@pytest.fixture(scope='module')
def transfer(panto):
    """Return the line and a run from span 2 to span 9 over the overlap [120, 210] m."""
    line = small_line()
    r = simulate(panto, line, speed=SPEED, x0=60.0, distance=210.0)
    return line, r


@pytest.mark.parametrize('overlap', [{'spans': 0},
                                     {'spans': 3, 'heights': HEIGHTS}])
def test_single_section_with_the_overlap_switched_off_equals_todays_line(panto, overlap):
    # One finite section has no neighbour to overlap: run through the two-wire path
    # (OverlapLine, PantographSide.advance_wires) it is today's FE line.
    small = {'spans': {'number': 4, 'length': 60.0},
             'mesh': {'element_length': 1.0, 'band': 15.0}, 'evaluation_spans': [1, 3]}
    today = load_catenary('en50318_reference', small)
    line = load_catenary('en50318_reference', dict(small, line={'overlap': overlap}))
    assert isinstance(line, OverlapLine) and not isinstance(today, OverlapLine)
    assert line.length == today.length
    a = simulate(panto, today, speed=SPEED, x0=60.0, distance=90.0)
    b = simulate(panto, line, speed=SPEED, x0=60.0, distance=90.0)
    assert a.force.size == b.force.size == 1296
    for key in ('force', 'head_z', 'wire_z', 'wire_v'):
        np.testing.assert_allclose(getattr(b, key), getattr(a, key), rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.wire_forces[:, 0], a.force, rtol=0, atol=1e-9)
    assert np.all(b.wire_forces[:, 1] == 0.0)
    assert a.force.std() > 5.0     # a real dynamic run, not a flat line
    qa, qb = a.quality(), b.quality()
    assert qb.fm == pytest.approx(qa.fm, abs=1e-9)
    assert qb.s == pytest.approx(qa.s, abs=1e-9)


def test_the_two_wires_forces_sum_to_the_contact_force(transfer):
    line, r = transfer
    assert r.wire_forces.shape == (r.force.size, 2)
    np.testing.assert_allclose(r.wire_forces.sum(axis=1), r.force, rtol=0, atol=1e-9)
    both = (r.wire_forces > 1.0).all(axis=1)
    # The panhead carries both wires where the lifted leaving wire meets the entering
    # one near the middle of the centre span (their design heights cross at 165 m), and
    # only there: the handover takes about a metre.
    assert both.sum() >= 10
    xs = r.position[both]
    assert 155.0 < xs.min() and xs.max() < 175.0 and xs.max() - xs.min() < 3.0
    # A carries the force before the overlap, B after it.
    before, after = r.position < 120.0, r.position > 210.0
    assert np.all(r.wire_forces[before, 1] == 0.0) and r.wire_forces[before, 0].mean() > 80
    assert np.all(r.wire_forces[after, 0] == 0.0) and r.wire_forces[after, 1].mean() > 80
    assert 90.0 < r.force.mean() < 150.0


def test_the_out_of_running_wire_force_falls_to_zero_where_it_rises_away(transfer):
    line, r = transfer
    x, f = r.position, r.wire_forces
    # A (leaving) rises 0 / 0.15 / 0.5 m at 150 / 180 / 210 m: no force past 180 m.
    a_up = (x >= 180.0) & (x <= 210.0)
    assert a_up.sum() > 300 and np.all(f[a_up, 0] == 0.0)
    assert f[(x >= 120.0) & (x < 150.0), 0].mean() > 80.0
    # B (entering) comes down 0.5 / 0.15 / 0 m at 120 / 150 / 180 m: none before 150 m.
    b_up = (x >= 120.0) & (x <= 150.0)
    assert np.all(f[b_up, 1] == 0.0)
    assert f[(x > 180.0) & (x <= 210.0), 1].mean() > 80.0
    # Where a wire carries no force the panhead is below it (it rose away, not a gap).
    gap = r.wire_heights[a_up, 0] - r.head_z[a_up]
    assert gap.min() > 0.03


def test_sections_keep_their_own_tension_and_static_shape():
    line = small_line(b_tension=15_000.0)
    ma, mb = line.model(0), line.model(1)
    assert ma.cw['tension'] == 20_000.0 and mb.cw['tension'] == 15_000.0
    # The out-of-running ends are raised as stated, at their supports.
    np.testing.assert_allclose(ma.support_rise()[-4:], HEIGHTS['outgoing'])
    np.testing.assert_allclose(mb.support_rise()[:4], HEIGHTS['incoming'])
    np.testing.assert_allclose(ma.z0[4 * ma.support_nodes][-4:], HEIGHTS['outgoing'],
                               atol=1e-9)
    # The messenger rises with it: the droppers keep the open spans' lengths.
    open_len = ma.dropper_length[:5]
    np.testing.assert_allclose(ma.dropper_length[-5:], open_len, rtol=0.02)
    geo = line.geometry()
    assert [(s['name'], s['start'], s['end'], s['tension']) for s in geo.sections] == [
        ('A', 0.0, 210.0, 20_000.0), ('B', 120.0, 330.0, 15_000.0)]
    assert geo.overlaps == [{'start': 120.0, 'end': 210.0, 'spans': 3}]
    assert geo.as_dict()['overlaps'] == geo.overlaps
    assert len(geo.supports) == 12 and geo.supports[-1] == 330.0


def test_the_shipped_line_is_an_endless_chain_of_two_sections():
    line = load_catenary('en50318_overlap')
    assert line.repeat and line.period == 840.0
    geo = line.geometry()
    assert geo.period == 840.0
    assert geo.overlaps == [{'start': 0.0, 'end': 180.0, 'spans': 3},
                            {'start': 420.0, 'end': 600.0, 'spans': 3}]
    around = geometry_around(geo, 2000.0, 300.0, 300.0)
    assert [(o['start'], o['end']) for o in around.overlaps] == [(1680.0, 1860.0),
                                                                   (2100.0, 2280.0)]
    assert around.supports == [1740.0 + 60.0 * i for i in range(10)]
    assert line.covering(1700.0) == [3, 4] and line.covering(1900.0) == [4]
    # Instances two apart share a model (mesh and factors built once).
    assert line.model(4) is line.model(6) and line.model(4) is not line.model(5)
    assert line.evaluation_window() == (240.0, float('inf'))


@pytest.mark.parametrize('changes, match', [
    ({'sections': [{'name': 'A'}, {'name': 'B', 'spans': {'length': 50.0}}]},
     'span lengths must agree'),
    ({'sections': [{'name': 'A'}, {'name': 'B', 'spans': {'number': 3}}]},
     'needs at least 4'),
    ({'repeat': True, 'sections': [{'name': 'A', 'spans': {'number': 6}}, {'name': 'B'}]},
     'needs at least 7'),
    ({'overlap': {'spans': 0}}, 'overlap.spans must be >= 1'),
    ({'overlap': {'spans': 2, 'heights': HEIGHTS}}, 'must give 3 heights'),
    ({'overlap': {'spans': 3, 'heights': HEIGHTS, 'rise': 1}}, "unknown key.*'rise'"),
])
def test_bad_overlap_configs_name_the_culprit(changes, match):
    with pytest.raises(ConfigError, match=match):
        small_line(**changes)


def test_what_cannot_take_two_wires_refuses_clearly(panto):
    with pytest.raises(ConfigError, match='no moving window'):
        load_catenary('en50318_reference', {'line': {'overlap': {'spans': 0}},
                                            'window': {'moving': True}})
    with pytest.raises(ConfigError, match='modal window has one contact wire'):
        load_catenary('en50318_modal_window', {'line': {'overlap': {'spans': 3}}})
    line = small_line()
    with pytest.raises(ValueError, match='takes one pantograph'):
        simulate(None, line, speed=SPEED, pantographs=[panto, panto], spacing=100.0,
                 distance=10.0)
    line.reset(165.0, 100.0)
    with pytest.raises(ValueError, match='one force per contact wire'):
        line.step(1e-3, 165.1, 100.0)


def test_exact_two_wire_tick_equals_fine_runge_kutta(panto):
    # Both wires in contact: the exact tick (2 kc against the wires' mean) against a
    # Runge-Kutta tick of many sub-steps summing the two penalty forces.
    contact = PenaltyContact(50_000.0, 10.0)
    exact = LinearStepper(panto, contact, 1e-3)
    rk = PantographStepper(panto, contact, 1e-3, substeps=200)
    x = panto.static_state(0.0, contact.stiffness)
    wires = [(-0.0005, 0.05), (0.0008, -0.02)]
    assert all(exact.contact_force(x, z, v) > 0 for z, v in wires)
    for _ in range(5):
        x1 = exact.step_wires(0.0, x, wires)
        x2 = rk.step_wires(0.0, x, wires)
        np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-10)
        assert not np.allclose(x1, exact.step(0.0, x, *wires[0]), atol=1e-7)
        x = x1


def test_indices_inside_and_outside_the_overlaps_split_the_window(transfer):
    from panto_ros.physics import quality
    line, r = transfer
    window = r.evaluation_window
    ovs = line.overlaps()
    assert ovs == [(120.0, 210.0)]
    zones = quality.overlap_zones(r.force, r.position, ovs, time=r.time, window=window)
    whole = r.quality()
    assert zones['overlap'].samples + zones['open'].samples == whole.samples
    assert zones['overlap'].samples == np.count_nonzero(
        (r.position >= 120.0) & (r.position <= 210.0))
    assert max(zones['overlap'].max, zones['open'].max) == whole.max
    assert zones['overlap'].loss_events + zones['open'].loss_events >= whole.loss_events
    # A mask of the whole window is compute()'s report, filtered or not.
    inwin = (r.position >= window[0]) & (r.position < window[1])
    for hz in (None, 20.0):
        a = quality.compute(r.force, r.position, time=r.time, window=window, filter_hz=hz)
        b = quality.compute_masked(r.force, r.position, inwin, time=r.time, filter_hz=hz)
        for k in ('fm', 's', 'min', 'max', 'offline_rate', 'loss_of_contact_percent',
                  'loss_events', 'samples', 'distance', 'duration'):
            assert getattr(b, k) == pytest.approx(getattr(a, k), rel=1e-12, abs=1e-12), k


def test_simulate_reports_each_wires_share(transfer):
    from panto_ros.commands import simulate as cmd
    line, r = transfer
    out = cmd._wires_dict(r, line, 'default', None)
    assert [(w['wire'], w['sections']) for w in out['wires']] == [(1, ['A']), (2, ['B'])]
    assert sum(w['share'] for w in out['wires']) == pytest.approx(1.0, abs=1e-12)
    ev = r.evaluation_window
    sel = (r.position >= ev[0]) & (r.position < ev[1])
    assert out['wires'][0]['fm'] == pytest.approx(r.wire_forces[sel, 0].mean())
    assert out['overlaps'] == [[120.0, 210.0]]
    assert set(out['zones']) == {'overlap', 'open'}


def test_panto_run_takes_a_line_with_overlaps_with_one_simulated_pantograph(tmp_path):
    import dataclasses

    from panto_ros.run.config import load_run_config
    from panto_ros.run.plan import plan_run
    base = dataclasses.replace(load_run_config(), catenary='en50318_overlap', duration=2.0)
    plan = plan_run(base, tmp_path / 'ok')
    assert plan.steps > 0
    # Realtime: no moving window for it (each tension section is modelled whole).
    rt = plan_run(dataclasses.replace(base, mode='realtime'), tmp_path / 'rt')
    assert not any('window.moving' in n for n in rt.notes)
    for changes, match in (({'pantographs': 2, 'spacing': 200.0}, 'not --pantographs 2'),
                           ({'params': {'pantograph_sim': {'contact_damping': 5.0}}},
                            'needs contact_damping 0')):
        with pytest.raises(ConfigError, match=match):
            plan_run(dataclasses.replace(base, **changes), tmp_path / 'p')
        assert not (tmp_path / 'p').exists()


def test_an_endless_chain_recycles_the_models_of_passed_sections(panto):
    # Repeated A, B, A, ...: instance 2 (A again, from 240 m) reuses instance 0's model,
    # which was released when the panhead passed A's last support at 210 m.
    line = small_line(repeat=True)
    assert line.period == 240.0 and line.overlaps(0.0, 400.0)[1:3] == [(120.0, 210.0),
                                                                       (240.0, 330.0)]
    assert line.model(2) is line.model(0)
    r = simulate(panto, line, speed=SPEED, x0=180.0, distance=170.0)
    assert sorted(line.active) == [2]
    x, f = r.position, r.wire_forces
    np.testing.assert_allclose(f.sum(axis=1), r.force, rtol=0, atol=1e-9)
    assert np.all(f[(x > 210.0) & (x < 240.0), 0] == 0.0)       # on B alone
    assert np.all(f[x > 330.0, 1] == 0.0) and f[x > 330.0, 0].mean() > 80.0   # on A again
    assert r.force.min() >= 0.0 and 90.0 < r.force.mean() < 150.0


def test_the_overlap_study_plans_both_speeds_and_its_table_has_zone_columns(tmp_path,
                                                                          transfer):
    from panto_ros.analysis import sweep as sw
    from panto_ros.physics import quality
    study = sw.load_study('overlap_300')
    specs = sw.plan(study)
    assert [s.speed_kmh for s in specs] == [250.0, 300.0]
    assert specs[0].catenary == 'en50318_overlap' and specs[0].window == (240.0, 1680.0)
    line, r = transfer
    zones = quality.overlap_zones(r.force, r.position, line.overlaps(), time=r.time)
    row = {c: 1.0 for c in sw.COLUMNS}
    row.update({f'{z}_{k}': getattr(q, k) for z, q in zones.items()
                for k in sw.ZONE_FIGURES})
    sw.write_csv([row], tmp_path / 't.csv', 'speed')
    head, values = (tmp_path / 't.csv').read_text().splitlines()
    cols = head.split(',')
    assert cols[-2 * len(sw.ZONE_FIGURES):][:2] == ['overlap_fm', 'overlap_s']
    assert float(values.split(',')[cols.index('open_fm')]) == zones['open'].fm
    assert 'overlap' in sw.format_table([dict(row, status='ok', checks_passed=True)],
                                        'speed')


def test_monolithic_step_takes_both_wires(panto, transfer):
    from panto_ros.physics.simulation import simulate_monolithic
    # One section: the monolithic run equals today's FE line's.
    small = {'spans': {'number': 4, 'length': 60.0},
             'mesh': {'element_length': 1.0, 'band': 15.0}, 'evaluation_spans': [1, 3]}
    today = load_catenary('en50318_reference', small)
    one = load_catenary('en50318_reference', dict(small, line={'overlap': {'spans': 0}}))
    a = simulate_monolithic(today, panto, speed=SPEED, dt=1e-3, x0=60.0, x1=120.0)
    b = simulate_monolithic(one, panto, speed=SPEED, dt=1e-3, x0=60.0, x1=120.0)
    np.testing.assert_allclose(b['force'], a['force'], rtol=0, atol=1e-9)
    cols = [list(a['support_x']).index(x) for x in b['support_x']]
    assert b['support_x'].tolist() == [60.0, 120.0, 180.0, 240.0]
    np.testing.assert_allclose(b['uplift'], a['uplift'][:, cols], rtol=0, atol=1e-12)
    # Two wires: the forces sum, and the run agrees with the partitioned one.
    line, r = transfer
    m = simulate_monolithic(small_line(), panto, speed=SPEED, dt=1e-3, x0=60.0, x1=270.0)
    assert m['force'].size == r.force.size
    sel = (r.position >= 120.0) & (r.position <= 210.0)
    assert m['force'][sel].mean() == pytest.approx(r.force[sel].mean(), abs=1.0)
    assert m['force'][sel].std() == pytest.approx(r.force[sel].std(), rel=0.05)
    assert m['uplift'].max() > 0.02
    np.testing.assert_allclose(m['wire_forces'].sum(axis=1), m['force'], rtol=0, atol=1e-9)
    both = m['position'][(m['wire_forces'] > 1.0).all(axis=1)]
    assert both.size >= 10 and 155.0 < both.min() and both.max() < 175.0


def test_a_streamed_run_reports_what_the_recorded_one_does(panto, transfer):
    line, r = transfer
    s = simulate(panto, small_line(), speed=SPEED, x0=60.0, distance=210.0, record=False,
                 filter_hz=20.0)
    assert s.force.size == 0 and s.wire_forces is None
    a, b = r.quality(filter_hz=20.0), s.quality(filter_hz=20.0)
    for k in ('fm', 's', 'min', 'max', 'offline_rate', 'loss_events', 'samples'):
        assert getattr(b, k) == pytest.approx(getattr(a, k), rel=1e-9, abs=1e-9), k


def test_each_wires_share_follows_from_the_total_force(panto, transfer):
    from panto_ros.physics.catenary.overlap import split_force
    kc, dt = 50_000.0, 1e-3
    assert split_force(0.0, [(0.0, 0.0), None], kc, dt) == [0.0, 0.0]
    assert split_force(100.0, [None, (0.01, 0.0)], kc, dt) == [0.0, 100.0]
    # Both in contact: z_h = 0.012 m against wires at 0.01 and 0.0105 m.
    f = split_force(175.0, [(0.01, 0.0), (0.0105, 0.0)], kc, dt)
    assert f == pytest.approx([100.0, 75.0], abs=1e-9)
    # Only the lower in contact: z_h = 0.0102 m, below the other wire (extrapolated).
    assert split_force(10.0, [(0.01, 0.0), (0.0, 10.5)], kc, dt) == pytest.approx(
        [10.0, 0.0], abs=1e-12)
    # Over the test run: the shares recovered from the sum are the pantograph's.
    from panto_ros.physics.simulation import CatenarySide, PantographSide
    line = small_line()
    side = PantographSide(panto, PenaltyContact(), dt)
    cat = CatenarySide(line, SPEED, dt, 150.0)
    panto.set_speed(SPEED)
    wires = cat.start_wires(side.initial_force(0.0))
    side.start_wires(wires)
    worst = both = 0.0
    for _ in range(400):
        fw = side.advance_wires(wires)
        got = split_force(sum(fw), wires, kc, dt)
        worst = max(worst, max(abs(a - b) for a, b in zip(got, fw)))
        both += min(fw) > 0
        wires = cat.advance_split(sum(fw), kc)
    assert both > 5 and worst < 1e-9


def test_bag_analysis_reports_the_overlaps_as_the_batch_does(transfer):
    # panto analyze and the monitor (ForceAnalysis), fed in blocks with the line's
    # geometry, give the indices in the overlaps and the open spans as overlap_zones.
    from panto_ros.analysis.analyze import ForceAnalysis, Options
    from panto_ros.physics import quality
    line, r = transfer
    geo = line.geometry().as_dict()
    window = r.evaluation_window
    want = quality.overlap_zones(r.force, r.position, line.overlaps(), time=r.time,
                                 window=window)
    ana = ForceAnalysis(Options(filter_hz=None, window=window), geo)
    v = np.full(r.time.size, r.speed)
    for a in range(0, r.time.size, 700):
        ana.add_odometry(r.time[a:a + 700], r.position[a:a + 700], v[a:a + 700])
        ana.add_force(r.time[a:a + 700], r.force[a:a + 700])
    got = ana.finish().info['zones']
    for zone in ('overlap', 'open'):
        for k in ('fm', 's', 'min', 'max', 'samples', 'loss_events', 'offline_rate'):
            assert got[zone][k] == pytest.approx(getattr(want[zone], k), rel=1e-9,
                                                 abs=1e-9), (zone, k)
    # An endless line's overlaps repeat with its period.
    ana = ForceAnalysis(Options(filter_hz=None, window=None),
                        {'period': 840.0, 'overlaps': [{'start': 0.0, 'end': 180.0}]})
    assert ana.in_overlap(np.array([100.0, 300.0, 900.0, 1700.0])).tolist() == [
        True, False, True, True]


def test_a_position_a_rounding_short_of_a_sections_anchor_is_on_the_line():
    """300 km/h from 0 m: the train's position at 3780 m (a section's anchor) is 4.5e-13 short.

    The section is over that position within the chain's tolerance, and its FE line took
    the local coordinate -4.5e-13 m as off the line: the catenary node died there.
    """
    line = load_catenary('en50318_overlap')
    x = CatenarySide(line, 300 / 3.6, 1e-3, 0.0).position_at(45360)
    assert min(x - line.start_of(k) for k in line.covering(x)) < 0.0   # the case itself
    line.reset(x - 0.5, 120.0)
    line.prepare(1e-3)
    line.step_wires(1e-3, x, [120.0, 0.0])
    assert len(line.active) == 2 and math.isfinite(line.last_force)
