"""Lines of several sections (``line.sections``): runs across section boundaries."""

import json
import math
import tracemalloc

import numpy as np
import pytest

from panto_ros import config
from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.catenary.base import geometry_around
from panto_ros.physics.catenary.simple import fit_span_stiffness
from panto_ros.physics.params import ConfigError
from panto_ros.physics.simulation import simulate

#: The FE reference line with spans of ``L``, its droppers at the same span fractions.
REF_DROPPERS = [5.0, 10.5, 17.0, 23.5, 30.0, 36.5, 43.0, 49.5, 55.0]


def sections(**b_changes) -> dict:
    """Override of simple_sections.yaml's sections, section B changed as given."""
    secs = config.load_raw('catenaries', 'simple_sections')['parameters']['line']['sections']
    secs = [dict(s) for s in secs]
    secs[1].update(b_changes)
    return {'line.sections': secs}


@pytest.fixture(scope='module')
def panto():
    return load_pantograph('en50318_reference')


def test_shipped_sections_are_the_fe_lines_static_stiffness():
    # The source of simple_sections.yaml: each section's k0 and a are the first
    # harmonic of the FE reference line's static stiffness with that section's spans.
    line = load_catenary('simple_sections')
    for name, c in line.sections:
        L = c.span
        fem = load_catenary('en50318_reference', {
            'spans.length': L, 'droppers.positions': [p * L / 60.0 for p in REF_DROPPERS]})
        xs = np.arange(4 * L, 5 * L + 0.01, 2.0)
        k0, a = fit_span_stiffness(xs, [fem.static_stiffness(x, 120.0) for x in xs], L,
                                   support=4 * L)
        assert c.k0 == pytest.approx(k0, rel=0.01), name
        assert c.variation == pytest.approx(a, rel=0.01), name
        assert c.damping == pytest.approx(2 * math.sqrt(20_000 * 1.35)), name


def test_stiffness_follows_the_section_and_steps_at_its_boundary():
    c = load_catenary('simple_sections')
    (na, a), (nb, b) = c.sections
    assert (a.span, a.n_spans, b.span, b.n_spans) == (60.0, 10, 50.0, 12)
    assert math.isinf(c.length)
    ka, kb = a.k0 * (1 + a.variation), b.k0 * (1 + b.variation)
    for period in (0, 1, 1000):          # the sequence repeats: 1200 m
        x0 = period * 1200.0
        assert c.section_at(x0 + 599.0) == na and c.section_at(x0 + 601.0) == nb
        # Just before the boundary: section A's support; at and after it, B's.
        assert c.stiffness(x0 + 600.0 - 1e-9) == pytest.approx(ka, rel=1e-9)
        assert c.stiffness(x0 + 600.0) == pytest.approx(kb, rel=1e-12)
        assert c.stiffness(x0 + 625.0) == pytest.approx(b.k0 * (1 - b.variation))
        assert c.stiffness(x0 + 30.0) == pytest.approx(a.k0 * (1 - a.variation))
        assert c.stiffness(x0 + 1200.0 - 1e-9) == pytest.approx(kb, rel=1e-9)
        assert c.stiffness(x0 + 1200.0) == pytest.approx(ka, rel=1e-12)
    assert kb / ka - 1 == pytest.approx(0.1447, abs=1e-3)   # the jump as configured
    # Equal support stiffness on both sides makes k continuous at the boundary.
    same = load_catenary('simple_sections', sections(
        k0=a.k0 * (1 + a.variation) / (1 + b.variation)))
    assert same.stiffness(600.0 - 1e-9) == pytest.approx(same.stiffness(600.0), rel=1e-9)


def test_presag_per_section_keeps_the_height_continuous():
    c = load_catenary('simple_sections', sections(presag=0.05))
    assert c.unloaded_height(30.0) == 0.0                         # A: level
    assert c.unloaded_height(625.0) == pytest.approx(-0.05)       # B: mid-span sag
    for x in (600.0, 650.0, 1200.0, 1800.0):
        assert c.unloaded_height(x - 1e-9) == pytest.approx(c.unloaded_height(x), abs=1e-9)


def test_geometry_lists_every_section_and_tiles_far_along():
    c = load_catenary('simple_sections')
    g = c.geometry()
    assert g.endless and g.period == 1200.0 and g.length == 1200.0
    assert [(s['start'], s['end'], s['span'], s['n_spans']) for s in g.sections] == [
        (0.0, 600.0, 60.0, 10), (600.0, 1200.0, 50.0, 12)]
    sup = np.array(g.supports)
    assert sup.size == 23 and np.allclose(np.diff(sup), [60.0] * 10 + [50.0] * 12)
    d = g.as_dict()
    assert d['sections'][1]['name'] == 'B 50 m spans' and d['endless']
    # 50 km on: the supports there are the tiled sequence's.
    near = geometry_around(g, 50_000.0, 100.0, 100.0)   # 50 000 = 41 x 1200 + 800
    assert near.supports == [49_900.0, 49_950.0, 50_000.0, 50_050.0, 50_100.0]
    assert [s['start'] for s in near.sections] == [49_800.0]
    near = geometry_around(g, 49_800.0, 100.0, 100.0)
    assert [(s['start'], s['end']) for s in near.sections] == [
        (48_600.0, 49_200.0), (49_200.0, 49_800.0), (49_800.0, 50_400.0)][1:]
    assert near.supports == [49_740.0, 49_800.0, 49_850.0, 49_900.0]
    # Evaluated from span 1 on, over the sequence's supports.
    assert c.evaluation_window() == (60.0, math.inf)
    fin = load_catenary('simple_sections', {'line.repeat': False})
    assert fin.length == 1200.0 and fin.evaluation_window() == (60.0, 1150.0)
    assert fin.geometry().period is None and fin.geometry().supports[-1] == 1200.0


def test_run_across_section_boundaries_matches_each_section_alone(panto):
    # Three periods (3600 m, six boundaries) at 250 km/h. Away from the boundaries the
    # point line forgets where it came from within a few spans, so over the inner
    # spans of each section the force must be that on a line of that section alone.
    v = 250 / 3.6
    cat = load_catenary('simple_sections')
    run = simulate(panto, cat, speed=v, x0=0.0, distance=3600.0)
    only_a = load_catenary('simple', {'line.repeat': True})
    only_b = load_catenary('simple_sections', {'line.sections': [
        {'span': 50.0, 'n_spans': 12, 'k0': 3407.8, 'variation': 0.353}]})
    ra = simulate(panto, only_a, speed=v, x0=0.0, distance=3600.0)
    rb = simulate(panto, only_b, speed=v, x0=0.0, distance=3600.0)
    assert run.position[-1] == pytest.approx(3600.0)
    assert np.all(np.isfinite(run.force))
    n_checked = 0
    for x0 in (1200.0, 2400.0):
        # Section A [x0, x0 + 600): against the 60 m line at the same positions
        # (1200 m is 20 of its spans); section B [x0 + 600, x0 + 1200): the 50 m line
        # 600 m behind (a whole number of its spans).
        for ref, lo, shift in ((ra, x0 + 180.0, 0.0), (rb, x0 + 750.0, 600.0)):
            sel = (run.position >= lo) & (run.position < lo + 300.0)
            xr = run.position[sel] - shift
            fr = np.interp(xr, ref.position, ref.force)
            s = run.force[sel].std(ddof=1)
            assert np.abs(run.force[sel] - fr).max() < 0.01 * s
            n_checked += 1
    assert n_checked == 4
    # And the sections do differ: the 50 m spans give another force.
    fa = run.force[(run.position >= 1380.0) & (run.position < 1680.0)]
    fb = run.force[(run.position >= 1950.0) & (run.position < 2250.0)]
    assert abs(fa.std(ddof=1) - fb.std(ddof=1)) > 0.5
    # A step of k at a boundary steps the massless wire's rate (by dk u / c), so the
    # force steps in one tick, up where the line stiffens (A -> B), down where it
    # softens (measured at 250 km/h: +5.95 N and -5.70 N, 27 x the 99th percentile
    # of the tick-to-tick change); where both supports have the same k, no step.
    steps = boundary_steps(run)
    p99 = np.percentile(np.abs(np.diff(run.force)), 99)
    assert all(d > 10 * p99 for d in steps[0::2]) and all(d < -10 * p99 for d in steps[1::2])
    same = load_catenary('simple_sections', sections(k0=2912.5 * 1.383 / 1.353))
    smooth = simulate(panto, same, speed=v, x0=0.0, distance=3600.0)
    assert max(abs(d) for d in boundary_steps(smooth)) < 2 * p99


def boundary_steps(run) -> list[float]:
    """Largest tick-to-tick force change (N, signed) at each section boundary."""
    df = np.diff(run.force)
    out = []
    for xb in np.arange(600.0, run.position[-1] - 1.0, 600.0):
        i = int(np.searchsorted(run.position, xb))
        near = df[i - 3:i + 3]
        out.append(float(near[np.argmax(np.abs(near))]))
    return out


def test_long_run_keeps_the_line_state_bounded():
    # 100 km in 1 m steps (83 periods): the line allocates nothing that grows.
    c = load_catenary('simple_sections')
    c.reset_multi([200.0, 0.0], [120.0, 120.0])
    tracemalloc.start()
    x = 0.0
    for _ in range(5_000):                    # warm-up: caches, float pools
        x += 1.0
        c.step_multi(1e-3, [x + 200.0, x], [120.0, 120.0])
    base, _ = tracemalloc.get_traced_memory()
    for _ in range(100_000):
        x += 1.0
        c.step_multi(1e-3, [x + 200.0, x], [120.0, 120.0])
    now, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert now - base < 10_000                # bytes
    assert all(np.isfinite(c.wires()).ravel())


@pytest.mark.parametrize('sections, match', [
    ([], 'at least one section'),
    ([{}, {'nominal_height': 5.0}], r"sections\[1\].*'nominal_height'.*whole line"),
    ([{}, {'spann': 50.0}], r"sections\[1\].*unknown key.*'spann'"),
    ([{'k0': -3.0}], r"sections\[0\].*'k0' must be > 0"),
    ([{}, {'droppers': {'spacing': 'x'}}], r"sections\[1\]: droppers.*'spacing'"),
])
def test_bad_sections_name_the_section(sections, match):
    with pytest.raises(ConfigError, match=match):
        load_catenary('simple', {'line': {'repeat': True, 'sections': sections}})


def test_evaluation_spans_past_a_finite_line_of_sections():
    with pytest.raises(ConfigError, match='evaluation_spans'):
        load_catenary('simple_sections', {'line.repeat': False, 'evaluation_spans': [1, 30]})


def test_analyze_reads_a_bag_over_several_sections(panto, tmp_path, capsys):
    # ``panto analyze`` on a recorded run across three boundaries: the geometry the
    # bag carries lists the sections, and the report is the batch run's.
    from panto_ros import cli
    from panto_ros.analysis.analyze import geometry_from_catenary
    from panto_ros.bag.cdr import write_simulation_bag
    line = load_catenary('simple_sections')
    res = simulate(panto, line, speed=250 / 3.6, x0=0.0, distance=1900.0)
    geo = geometry_from_catenary(line)
    assert [s['span'] for s in geo['sections']] == [60.0, 50.0]
    write_simulation_bag(tmp_path / 'run', res, geometry=geo)
    assert cli.main(['analyze', str(tmp_path / 'run'), '--json', '--no-progress']) == 0
    q = json.loads(capsys.readouterr().out)['quality']
    want = res.quality(20.0)
    assert q['window'][0] == 60.0
    for key in ('fm', 's', 'max', 'min', 'distance'):
        assert q[key] == pytest.approx(getattr(want, key), rel=1e-9), key


# ---------------------------------------------------------------- the FE line
FE_A = {'name': 'A', 'spans': {'number': 5}}
FE_B = {'name': 'B', 'spans': {'number': 6, 'length': 50.0},
        'droppers': {'positions': [p * 50.0 / 60.0 for p in REF_DROPPERS]}}
FE_LINE = {'line': {'repeat': False, 'sections': [FE_A, FE_B, FE_A]},
           'evaluation_spans': [1, 15]}


def test_fe_line_of_sections_has_each_sections_spans():
    fe = load_catenary('en50318_reference', FE_LINE)
    g = fe.geometry()
    assert fe.length == 900.0 and fe.n_spans == 16
    assert np.allclose(np.diff(g.supports), [60.0] * 5 + [50.0] * 6 + [60.0] * 5)
    assert [(s['name'], s['start'], s['end']) for s in g.sections] == [
        ('A', 0.0, 300.0), ('B', 300.0, 600.0), ('A', 600.0, 900.0)]
    d = np.asarray(g.droppers)
    assert d.size == 16 * 9
    assert d[45] == pytest.approx(300.0 + 5.0 * 50.0 / 60.0)    # B's first dropper
    assert fe.evaluation_window() == (60.0, 840.0)
    # The contact wire at its design height (level) at every support and dropper, and
    # the droppers in tension, in every section's static shape.
    held = np.concatenate([fe.support_nodes, fe.dropper_nodes])
    assert np.abs(fe.z0[4 * held]).max() < 1e-9 and np.all(fe.T0 > 0)
    assert np.allclose(fe.x[fe.dropper_nodes], d)


def test_fe_window_over_sections_is_the_fixed_line_of_sections(panto):
    # The window (one damping-layer span, 8 spans) moves along the finite line of
    # sections A B A, taking the next section's spans at each shift, and the force is
    # that of the FE line of the same sections built whole. Measured: identical while
    # the window holds the anchor (6e-12 of s), then within 0.23 % of s over B and
    # 1.05 % of s past the second boundary (Fm 0.02 %, s 0.01 %); a line of 60 m spans
    # only differs by 118-490 % of s, so the sections are what the window runs.
    v = 300 / 3.6
    fixed = load_catenary('en50318_reference', FE_LINE)
    moving = load_catenary('en50318_reference', dict(
        FE_LINE, **{'window.moving': True, 'window.absorber_spans': 1,
                    'window.tail_spans': 0}))
    ref = simulate(panto, fixed, speed=v, x0=0.0, distance=700.0)
    win = simulate(panto, moving, speed=v, x0=0.0, distance=700.0)
    assert moving.W == 8 and moving.shifts == 8 and len(moving._models) == 9
    # Memory: the meshes of the windows seen are kept, factors only for the last few,
    # which the line's 9 windows exceed (the realtime node warns of it).
    assert sum(1 for m in moving._models.values() if m._factors) <= 4
    assert moving.refactors_at_shifts
    assert not load_catenary('en50318_reference', {'line.repeat': True}).refactors_at_shifts
    for lo, hi, tol in ((60.0, 300.0, 1e-9), (300.0, 600.0, 0.005), (600.0, 700.0, 0.02)):
        sel = (ref.position >= lo) & (ref.position < hi)
        s = ref.force[sel].std(ddof=1)
        assert np.abs(win.force[sel] - ref.force[sel]).max() < tol * s, (lo, hi)
        assert win.force[sel].mean() == pytest.approx(ref.force[sel].mean(), rel=1e-3)
        assert win.force[sel].std(ddof=1) == pytest.approx(s, rel=1e-3)
    uniform = load_catenary('en50318_reference', {
        'spans.number': 16, 'window.moving': True, 'window.absorber_spans': 1,
        'window.tail_spans': 0})
    other = simulate(panto, uniform, speed=v, x0=0.0, distance=700.0)
    sel = (ref.position >= 300.0) & (ref.position < 600.0)
    assert np.abs(other.force[sel] - ref.force[sel]).max() > ref.force[sel].std(ddof=1)


def test_fe_endless_line_of_sections_keeps_a_bounded_set_of_windows(panto):
    # Sections of 2 spans each (period 220 m, 4 spans): the 26-span window sees every
    # start of the sequence within the first period, then only those again.
    line = {'line': {'repeat': True, 'sections': [
        {'name': 'A', 'spans': {'number': 2}},
        dict(FE_B, spans={'number': 2, 'length': 50.0})]}}
    cat = load_catenary('en50318_reference', line)
    assert math.isinf(cat.length) and cat.period == 220.0
    r = simulate(panto, cat, speed=300 / 3.6, x0=0.0, distance=1300.0)
    assert cat.shifts == cat.span_index(1300.0) - 12 and cat.shifts >= 10
    assert len(cat._models) <= 5                       # k0 = 0, then 4 starts mod 4
    assert sum(1 for m in cat._models.values() if m._factors) <= 4
    assert np.all(np.isfinite(r.force))
    assert r.position[-1] == pytest.approx(1300.0)
    # Period after period the force repeats its character (the window moves from 660 m).
    s1 = r.force[(r.position >= 440) & (r.position < 660)].std(ddof=1)
    for lo in (660, 880):
        s2 = r.force[(r.position >= lo) & (r.position < lo + 220)].std(ddof=1)
        assert s2 == pytest.approx(s1, rel=0.05)
    g = cat.geometry()
    assert g.period == 220.0 and g.supports == [0.0, 60.0, 120.0, 170.0, 220.0]


def test_fe_sections_may_not_change_the_wires():
    bad = dict(FE_B, contact_wire={'tension': 27_000.0})
    with pytest.raises(ConfigError, match=r"sections\[1\]: 'contact_wire.tension' differs.*"
                                          r'overlap span'):
        load_catenary('en50318_reference', {'line': {'sections': [FE_A, bad]}})
    with pytest.raises(ConfigError, match='evaluation_spans'):
        load_catenary('en50318_reference', dict(FE_LINE, evaluation_spans=[1, 17]))


# ---------------------------------------------------------------- the modal window
#: A small modal window (4 spans, 1 behind, modes to 40 Hz) for the cheap checks.
MODAL_SMALL = {'window.spans': 4, 'window.behind': 1, 'window.modes_up_to': 40.0,
               'evaluation_spans': [1, 3]}
#: Sections of 2 spans each, A of 60 m, B of 50 m, endless (period 220 m, 4 spans).
SHORT_SECTIONS = {'line': {'repeat': True, 'sections': [
    {'name': 'A', 'spans': {'number': 2}}, dict(FE_B, spans={'number': 2, 'length': 50.0})]}}


@pytest.fixture(scope='module')
def modal_sections():
    return load_catenary('en50318_modal_window', dict(MODAL_SMALL, **SHORT_SECTIONS))


def test_modal_window_takes_sections(modal_sections, panto):
    cat = modal_sections
    # One set of modes per window start over the 4 spans of the sequence (all differ),
    # and one shift operator per move between consecutive starts, built before a tick.
    assert cat.n_compositions == 4 and len(cat._ops) == 4
    assert cat._keys == [(0, 0, 1, 1), (0, 1, 1, 0), (1, 1, 0, 0), (1, 0, 0, 1)]
    g = cat.geometry()
    assert math.isinf(cat.length) and cat.period == 220.0 and g.period == 220.0
    assert g.supports == [0.0, 60.0, 120.0, 170.0, 220.0]
    assert [(s['name'], s['start'], s['end']) for s in g.sections] == [
        ('A', 0.0, 120.0), ('B', 120.0, 220.0)]
    assert cat.evaluation_window() == (60.0, math.inf)
    # The window's FE model and first support follow the span layout, 10 periods on.
    x = 10 * 220.0 + 130.0                       # in a B span, 10 m past its support
    cat.reset(x, 0.0)
    assert cat.k0 == 40 + 2 - 1 and cat.offset == 2200.0 + 60.0
    assert cat.fe.span_lengths.tolist() == [60.0, 50.0, 50.0, 60.0]
    # Two identical sections are the line of one section: the same force.
    same = {'line': {'repeat': True, 'sections': [{}, {}]}}
    two = load_catenary('en50318_modal_window', dict(MODAL_SMALL, **same))
    one = load_catenary('en50318_modal_window', dict(MODAL_SMALL, **{'line.repeat': True}))
    assert two.n_compositions == 1 and two.period == 1200.0
    runs = [simulate(panto, c, speed=300 / 3.6, x0=0.0, distance=200.0) for c in (two, one)]
    assert two.shifts == one.shifts == 2
    assert np.abs(runs[0].force - runs[1].force).max() < 1e-9


def test_modal_window_runs_a_finite_line_of_sections_to_its_end(panto):
    # A B A, 3 spans each (510 m): the 4-span window's 6 starts are 6 compositions
    # (AAAB ... BAAA), 5 moves between them, no wrap-around; the run ends at the
    # line's anchor with the window on its last 4 spans.
    secs = [dict(FE_A, spans={'number': 3}), dict(FE_B, spans={'number': 3, 'length': 50.0}),
            dict(FE_A, spans={'number': 3})]
    cat = load_catenary('en50318_modal_window', dict(
        MODAL_SMALL, line={'repeat': False, 'sections': secs}, evaluation_spans=[1, 8]))
    assert cat.n_compositions == 6 and len(cat._ops) == 5
    assert cat.length == 510.0 and cat.evaluation_window() == (60.0, 450.0)
    r = simulate(panto, cat, speed=250 / 3.6, x0=0.0)
    assert r.position[-1] == pytest.approx(510.0)
    assert cat.k0 == 9 - 4 and cat.shifts == 5
    assert cat.fe.span_lengths.tolist() == [50.0, 60.0, 60.0, 60.0]
    q = r.quality(filter_hz=20.0)
    assert 110.0 < q.fm < 120.0 and 20.0 < q.s < 30.0     # measured 115.7 N, 25.2 N


def test_modal_window_refuses_a_tension_section():
    bad = dict(FE_B, contact_wire={'tension': 27_000.0})
    with pytest.raises(ConfigError, match=r"sections\[1\]: 'contact_wire.tension' differs.*"
                                          r'overlap span'):
        load_catenary('en50318_modal_window', {'line': {'sections': [FE_A, bad]}})


def test_modal_shift_keeps_a_static_shape_across_compositions(modal_sections):
    # Settled under a constant force in the window from span k - 1, the line is
    # carried by the shift projection into the window from span k (another
    # composition at every k here): the wire under the force must be the new
    # window's own static solution. Measured: 7.5e-5 - 9.3e-5 of the deflection at the
    # force (8.3e-5 on a line of one section: the modal truncation of the static
    # shape), 0.8-0.9 % of it at worst over the window's contact wire (near the span
    # entering, which starts from its static shape). A projection that took the wrong
    # nodes (the spans are 60 and 50 m, so the dofs kept differ per composition) is
    # off by the wire's whole sag between droppers.
    cat = modal_sections
    F = 150.0
    for k in range(1, 5):
        x = cat._x0(k + 1) + 0.4 * (cat._x0(k + 2) - cat._x0(k + 1))   # behind = 1
        cat.reset(x, F)
        cat.k0 -= 1                               # the same state, one window back
        cat._use(cat._comps[cat._key_at(cat.k0)])
        cat.offset = cat._x0(cat.k0)
        u = cat.fe.static_response(x - cat.offset, F)
        cat.q = cat.Phi.T @ (cat.fe.Mcsr @ u)     # = Omega^-2 Phi^T K u
        cat.qd = cat.qdd = np.zeros(cat.n_modes)
        key = cat._key
        cat._shift(k)
        assert cat._key != key and cat.k0 == k
        phi, _, z0, _ = cat._row(x)
        ub = cat.fe.static_response(x - cat.offset, F)
        qb = cat.Phi.T @ (cat.fe.Mcsr @ ub)
        deflection = float(phi @ qb)
        assert deflection > 0.05                  # m: 56-67 mm under 150 N
        assert float(phi @ cat.q) == pytest.approx(deflection, rel=3e-4), k
        wc = slice(0, None, 4)
        field = (cat.Phi @ cat.q)[wc] - (cat.Phi @ qb)[wc]
        assert np.abs(field).max() < 0.02 * deflection, k


def test_modal_window_of_sections_takes_several_contacts(modal_sections):
    # A second contact point 30 m ahead carrying no force: the leading point's wire is
    # that of the single-contact step, across the boundaries of the sections.
    cat = modal_sections
    dt, v, F = 1e-3, 300 / 3.6, 120.0
    cat.reset(0.0, F)
    single = []
    for i in range(1, 3001):
        cat.step(dt, v * dt * i, F)
        single.append(cat.wire())
    assert cat.shifts >= 3
    cat.reset_multi([0.0, 30.0], [F, 0.0])
    assert cat.W == 4
    multi = []
    for i in range(1, 3001):
        x = v * dt * i
        cat.step_multi(dt, [x, x + 30.0], [F, 0.0])
        multi.append(cat.wires()[0])
    assert cat.shifts >= 3
    assert np.allclose(multi, single, rtol=0, atol=1e-9)


def test_a_prediction_across_composition_changes_leaves_the_line_as_it_was(modal_sections):
    # The rig bridge's shadow line restores a shallow copy of the model's attributes
    # after each prediction; a move between compositions inside the horizon switches
    # the window's arrays, which the copy must bring back.
    from panto_ros.physics.rig.compensation import LinePredictor
    v = 300 / 3.6
    forces = [120.0 + 10 * math.sin(k / 20) for k in range(3000)]   # 250 m
    plain = LinePredictor(modal_sections, v, 1e-3)
    plain.start(120.0)
    ref = [plain.sent(f) for f in forces]
    assert modal_sections.shifts == 3
    shadow = LinePredictor(modal_sections, v, 1e-3)
    shadow.start(120.0)
    for f, want in zip(forces, ref):
        z = shadow.sent(f)
        shadow.predict(0.01, *z)
        assert z == want  # exact: the same code in this process, as test_loop.py's
    assert modal_sections.shifts == 3


@pytest.mark.slow
@pytest.mark.acceptance  # ~33 s of CPU: out of CI's 15 minutes (pytest -m acceptance)
def test_modal_window_runs_a_line_of_sections_like_the_fe_window(panto):
    # The shipped 6-span modal window on the endless line of 2-span sections A (60 m)
    # and B (50 m), 1120 m at 300 km/h (9 section boundaries; evaluated over 220-1060 m,
    # past the first period, 7 boundaries), against the FE moving window of the same
    # sections. Measured (bench/bench_modal_sections.py): Fm +0.07 %, s -0.66 % at
    # 300 km/h (+0.06 % and -0.94 % at 250 km/h; sections of 3 spans: +0.06 %,
    # +0.45 %). The modal window of one section
    # is -1.4 % to -1.7 % in s against the FE line (docs/en50318.md), the error of the
    # reduction; s is held to 2 %, that reduction error with margin.
    v = 300 / 3.6
    modal = load_catenary('en50318_modal_window', SHORT_SECTIONS)
    fe = load_catenary('en50318_reference', SHORT_SECTIONS)
    assert modal.n_compositions == 4 and modal.W == 6
    win = (220.0, 1060.0)
    reps = []
    for cat in (modal, fe):
        r = simulate(panto, cat, speed=v, x0=0.0, distance=1120.0)
        assert r.position[-1] == pytest.approx(1120.0)
        reps.append(r.quality(filter_hz=20.0, window=win))
    assert modal.shifts == modal.span_index(1120.0) - 2 and modal.shifts >= 16
    m, f = reps
    assert m.fm == pytest.approx(f.fm, rel=0.005)
    assert m.s == pytest.approx(f.s, rel=0.02)
