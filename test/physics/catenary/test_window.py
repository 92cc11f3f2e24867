"""Moving-window FE line: reflection, state carried over shifts, EN 50318, N contacts."""

import math

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.catenary.base import geometry_around
from panto_ros.physics.params import ConfigError
from panto_ros.physics.simulation import simulate, simulate_monolithic
from panto_ros.validation import Check, judge
from panto_ros.validation.en50318 import RANGES, statistics

ENDLESS = {'line.repeat': True}


@pytest.fixture(scope='module')
def panto():
    return load_pantograph('en50318_reference')


@pytest.mark.slow
@pytest.mark.acceptance  # ~34 s of CPU: out of CI's 15 minutes (pytest -m acceptance)
def test_reflection_from_the_window_ends_is_negligible(panto):
    # At 250 km/h, where the window's front end reflected most (docs/en50318.md, 10):
    # the waves the pantograph sends ahead meet the front layer in the line's 1-8.5 Hz
    # passband, which a mass-proportional layer short enough to be cheap does not
    # absorb and the end dashpot reflects; the reflection reaches the pantograph after
    # D (1 / (c - v) + 1 / (c + v)), 6-12 s for the front layer 240-480 m ahead.
    # Reference: a 40-span fixed line from 540 m over 1320 m (19 s), long enough that
    # neither anchor's reflection comes back during the run (the wave sent back at the
    # start returns after 2 x0 / (c - v) = 20.6 s, the one sent ahead after
    # 2 (2400 - 540) / (c + v) = 19.5 s). bench_fem.py --window runs the full
    # comparison (80 spans, 2160 m, 200-300 km/h).
    v = 250 / 3.6
    long = load_catenary('en50318_reference', {'spans.number': 40})
    ref = simulate(panto, long, speed=v, x0=540.0, distance=1320.0)
    sel = ref.position >= 600.0                      # one span of start-up left out
    s_ref = ref.force[sel].std(ddof=1)

    def pointwise(override):
        cat = load_catenary('en50318_reference', dict(ENDLESS, **override))
        win = simulate(panto, cat, speed=v, x0=540.0, distance=1320.0)
        return cat, win, np.abs(win.force - ref.force)[sel].max()

    cat, win, diff = pointwise({})
    assert cat.W == 26 and cat.shifts == 19          # 6 tail + 4 layer spans each end
    # Tolerance: every sample within 4 % of the force's standard deviation, s within
    # 0.1 %, Fm within 0.01 % (measured 2.6 % of s, 0.004 % on s; over 2160 m in the
    # bench 3.1 %). The boundary before the tails (4 layer spans and the dashpots,
    # 14 spans) measured 22 % of s here, as over 2160 m: it fails this check.
    assert diff < 0.04 * s_ref
    assert win.force[sel].std(ddof=1) == pytest.approx(s_ref, rel=1e-3)
    assert win.force[sel].mean() == pytest.approx(ref.force[sel].mean(), rel=1e-4)
    _, _, before = pointwise({'window.tail_spans': 0})
    assert before > 0.15 * s_ref


def test_window_over_the_whole_short_line_is_the_fixed_line(panto):
    short = {'spans.number': 3, 'evaluation_spans': [1, 2]}
    fixed = load_catenary('en50318_reference', short)
    moving = load_catenary('en50318_reference', dict(short, **{'window.moving': True}))
    assert moving.W == 3
    a = simulate(panto, fixed, speed=80.0, distance=150.0)
    b = simulate(panto, moving, speed=80.0, distance=150.0)
    # Exact: a window over all 3 spans is the fixed line's FE model, stepped by the same
    # code in this process; any difference is the window doing something of its own.
    assert np.array_equal(a.force, b.force)


def test_the_loader_picks_the_window_model():
    # The loader (panto_ros.config), not fem.py, chooses the class: fem.py builds the
    # fixed line only and names the moving one's class if asked to build it.
    from panto_ros.config import read_yaml, resolve
    from panto_ros.physics.catenary.fem import FemCatenary
    from panto_ros.physics.catenary.window import MovingWindowFem
    from panto_ros.physics.params import ParamReader
    short = {'spans.number': 3, 'evaluation_spans': [1, 2]}
    assert type(load_catenary('en50318_reference', short)) is FemCatenary
    for moving in ({'window.moving': True}, ENDLESS):
        assert type(load_catenary('en50318_reference', {**short, **moving})) is MovingWindowFem
    params = read_yaml(resolve('catenaries', 'en50318_reference'))['parameters']
    params['line'] = {'repeat': True}
    with pytest.raises(ConfigError, match='built by window.MovingWindowFem'):
        FemCatenary.from_params(ParamReader(params, 'x.yaml'))
    with pytest.raises(ConfigError, match="'repeat' must be true or false"):
        load_catenary('en50318_reference', {'line.repeat': 'yes'})  # the reader names it


def test_endless_line_runs_past_its_sections_with_bounded_state(panto):
    cat = load_catenary('en50318_reference', ENDLESS)
    assert math.isinf(cat.length)
    r = simulate(panto, cat, speed=300 / 3.6, x0=0.0, distance=1000.0)  # > 600 m configured
    # behind 2 + layer 4 + tail 6 spans before it moves
    assert cat.shifts == int(1000.0 // 60.0) - 12
    # 14 spans on the 0.5 m mesh and 6 coarse tail spans each end (30 elements of at
    # most 2.2 m per span, 3 per dropper interval).
    fine = load_catenary('en50318_reference', {'spans.number': 14}).ndof
    assert cat.fe.ndof == fine + 2 * 6 * 4 * 30
    assert np.all(np.isfinite(r.force))
    # The force keeps its periodic character span after span across the shifts.
    s1 = r.force[(r.position >= 300) & (r.position < 540)].std(ddof=1)
    s2 = r.force[(r.position >= 540) & (r.position < 780)].std(ddof=1)
    s3 = r.force[(r.position >= 780) & (r.position < 1000)].std(ddof=1)
    assert s2 == pytest.approx(s1, rel=0.05)
    assert s3 == pytest.approx(s1, rel=0.05)
    assert r.position[-1] == pytest.approx(1000.0)


@pytest.mark.parametrize('speed', [250, 300])
def test_en50318_rows_from_the_moving_window(panto, speed):
    # The 16 rows computed with the moving window, over the 10-span reference line (its
    # anchors kept when the window reaches them) and over the endless line, over the
    # reference window 240-360 m. The issue asks Fm within 0.5 % and s within 3 % of
    # the fixed line. Measured: within 1e-6 relative (7e-7 on Fm at 250 km/h, the
    # window's residual reflection at its front end; 1e-12 at 300 km/h), since no wave
    # the window lets out would have come back from the real anchors before 420 m.
    fixed = load_catenary('en50318_reference')
    ref = statistics(fixed, simulate_monolithic(fixed, panto, speed=speed / 3.6, dt=1e-3,
                                                x0=0.0, x1=420.0))
    # On the 10-span line a window with one layer span and no tail (8 spans) has room
    # to move.
    for override in ({'window.moving': True, 'window.absorber_spans': 1,
                      'window.tail_spans': 0}, ENDLESS):
        cat = load_catenary('en50318_reference', override)
        hist = simulate_monolithic(cat, panto, speed=speed / 3.6, dt=1e-3, x0=0.0, x1=420.0)
        # The 8-span window moves; the endless line's 26-span window holds the anchor
        # at 0 until 720 m, so over 420 m only its open front end (layer and tail) acts.
        assert cat.shifts >= 1 if override is not ENDLESS else cat.model.open_ends[1]
        stats = statistics(fixed, hist)     # the reference line's evaluation window
        rows = [judge(Check(f'en50318/{speed}/{q}', RANGES[speed][q], float(stats[q])))
                for q in RANGES[speed]]
        assert len(rows) == 8
        assert [r.case for r in rows if r.status != 'reproduced'] == []
        for q in RANGES[speed]:
            assert stats[q] == pytest.approx(ref[q], rel=1e-5, abs=1e-9), q


def test_two_contact_points_superpose_on_the_fe_line():
    # Two contact points at one place, each with half the force, are one point with
    # the whole force; the multi-contact path is exercised with the slack droppers.
    short = {'spans.number': 4, 'evaluation_spans': [1, 3]}
    one = load_catenary('en50318_reference', short)
    two = load_catenary('en50318_reference', short)
    one.reset(70.0, 120.0)
    two.reset_multi([70.0, 70.0], [60.0, 60.0])
    x = 70.0
    for i in range(400):
        x += 0.08
        f = 120.0 + 400.0 * math.sin(0.05 * i)     # large enough to slacken droppers
        one.step(1e-3, x, f)
        two.step_multi(1e-3, [x, x], [0.5 * f, 0.5 * f])
    assert two.wires()[0] == pytest.approx(one.wire(), rel=1e-9, abs=1e-12)
    assert np.allclose(two.u, one.u, rtol=1e-9, atol=1e-14)


def test_two_pantographs_couple_through_the_line(panto):
    cat = load_catenary('en50318_reference', ENDLESS)
    pair = simulate(None, cat, speed=300 / 3.6, distance=500.0,
                    pantographs=[panto, load_pantograph('en50318_reference')], spacing=200.0)
    lead, trail = pair.pantographs
    assert pair is lead
    assert lead.position[0] == pytest.approx(trail.position[0] + 200.0)
    alone = simulate(panto, load_catenary('en50318_reference', ENDLESS), speed=300 / 3.6,
                     x0=0.0, distance=500.0)
    sel_t = trail.position >= 240.0
    sel_a = alone.position >= 240.0
    # The trailing pantograph rides the leading one's waves: its force differs from a
    # pantograph alone on the same spans by far more than the window's reflection.
    # (the two selections may differ by the one sample at 240 m: positions are sums of
    # floats, so compare the samples both have)
    m = min(sel_t.sum(), sel_a.sum())
    d = np.abs(trail.force[sel_t][:m] - alone.force[sel_a][:m])
    assert d.max() > 10.0


def test_geometry_of_an_endless_line_around_a_position():
    cat = load_catenary('en50318_reference', ENDLESS)
    geo = cat.geometry()
    assert geo.endless and geo.period == 60.0 and geo.supports == [0.0, 60.0]
    near = geometry_around(geo, 50_000.0, 100.0, 100.0)
    assert near.supports == [49_920.0, 49_980.0, 50_040.0, 50_100.0]
    # 3 of the span from 49 860 m (49 903, 49 909.5, 49 915) and 9 in each of 3 spans.
    assert len(near.droppers) == 30 and near.droppers[0] == pytest.approx(49_903.0)
    d = geo.as_dict()
    assert d['endless'] and d['period'] == 60.0 and d['length'] == 60.0
    assert len(d['droppers']) == 9
    fixed = load_catenary('en50318_reference').geometry()
    assert not fixed.endless and len(fixed.supports) == 11
    assert 'period' not in fixed.as_dict() and fixed.as_dict()['length'] == 600.0
    assert geometry_around(fixed, 300.0, 60.0, 60.0).supports == [240.0, 300.0, 360.0]


@pytest.mark.parametrize('name', ['simple', 'en50318_modal_window'])
def test_other_shipped_lines_repeat(name, panto):
    cat = load_catenary(name, ENDLESS)
    assert math.isinf(cat.length)
    r = simulate(panto, cat, speed=300 / 3.6, distance=900.0)   # past the 600 m configured
    assert np.all(np.isfinite(r.force)) and r.position[-1] == pytest.approx(900.0)
    assert 80.0 < r.force[r.position > 300].mean() < 150.0
    lo, hi = r.evaluation_window
    assert lo == 60.0 * (1 if name == 'simple' else 4) and hi > 900.0


def test_modal_window_end_dashpots_solve_the_full_modal_system():
    # The open ends' dashpots couple the modes (rank 4); the Woodbury step must solve
    # the full modal Newmark system: check H = PhiD A^-1 PhiD^T and one contact response.
    cat = load_catenary('en50318_modal_window', dict(ENDLESS, **{'spans.number': 3,
                                                                 'evaluation_spans': [1, 2],
                                                                 'window.spans': 3,
                                                                 'window.behind': 1}))
    dt = 1e-3
    inv, b1, b2, H, wood = cat._factor(dt)
    assert wood is not None
    c = 2 * cat.zeta * cat.omega
    A = np.diag(cat.omega ** 2 + 4 / dt ** 2 + (2 / dt) * c)
    A += (2 / dt) * cat.U.T @ np.diag(cat.cb) @ cat.U
    Ainv = np.linalg.inv(A)
    assert np.allclose(H, cat.PhiD @ Ainv @ cat.PhiD.T, rtol=1e-9, atol=1e-12 * abs(H).max())
    phi = cat.Phi[4 * 20]
    got = cat._apply_inverse_correction(phi * inv, wood)
    assert np.allclose(got, Ainv @ phi, rtol=1e-9, atol=1e-12 * abs(got).max())


def test_a_shift_carries_the_state_of_the_spans_kept(panto):
    cat = load_catenary('en50318_reference', ENDLESS)
    simulate(panto, cat, speed=300 / 3.6, x0=0.0, distance=779.0)   # just before a shift
    old = cat.model
    assert cat.k0 == 0 and old.open_ends == (False, True)
    assert old.coarse_spans == (0, 6)                  # no tail at the anchored end
    u, v, a, s = old.u.copy(), old.v.copy(), old.a.copy(), old._s.copy()
    cat._move(781.0)                                   # rear anchor left behind
    new = cat.model
    assert cat.k0 == 1 and new.open_ends == (True, True) and new is not old
    assert new.coarse_spans == (6, 6)

    def span(m, i):
        return slice(4 * int(m.support_nodes[i]), 4 * int(m.support_nodes[i + 1]) + 4)

    # Spans meshed alike in both windows (new 6..18, old 7..19) are relabelled exactly
    # (a copy: no arithmetic).
    for i in range(6, 19):
        for before, after in ((u, new.u), (v, new.v), (a, new.a)):
            assert np.array_equal(after[span(new, i)], before[span(old, i + 1)])
    # A span that changes mesh (old 20, the first of the front tail, is new 19 on the
    # fine mesh; old 1-6 become the rear tail) carries the coarse elements' own field:
    # equal at the nodes both meshes share (supports and droppers).
    for i_new, i_old in ((19, 20), (0, 1), (5, 6)):
        xn = new.x[new.support_nodes[i_new]:new.support_nodes[i_new + 1] + 1]
        xo = old.x[old.support_nodes[i_old]:old.support_nodes[i_old + 1] + 1]
        xn, xo = xn - xn[0], xo - xo[0]
        common = [x for x in xo if np.min(np.abs(xn - x)) < 1e-9]
        assert len(common) >= 11                       # 2 supports and 9 droppers
        for before, after in ((u, new.u), (v, new.v)):
            bo = before[span(old, i_old)].reshape(-1, 4)
            an = after[span(new, i_new)].reshape(-1, 4)
            for x in common:
                jo, jn = np.argmin(np.abs(xo - x)), np.argmin(np.abs(xn - x))
                assert an[jn] == pytest.approx(bo[jo], rel=1e-12, abs=1e-15)
    entering = span(new, new.n_spans - 1)
    for after in (new.u, new.v, new.a):
        assert not after[entering][4:].any()           # the span entering starts at rest
    nd = old.dropper_pos.size
    assert np.array_equal(new._s[:-nd], s[nd:])
    assert new.wire() == old.wire()


def test_tail_spans_per_end_and_bad_values():
    # One count serves both open ends; [behind, ahead] sets each (an end at a real
    # anchor has no tail, the contact points run over its spans).
    front = load_catenary('en50318_reference', dict(ENDLESS, **{'window.tail_spans': [0, 6]}))
    assert front.W == 20 and front.tail_spans == (0, 6)
    front.reset(1200.0, 120.0)
    assert front.model.open_ends == (True, True) and front.model.coarse_spans == (0, 6)
    both = load_catenary('en50318_reference', ENDLESS)
    assert both.W == 26 and both.model.coarse_spans == (0, 6)      # anchored at 0
    both.reset(1200.0, 120.0)
    assert both.model.coarse_spans == (6, 6)
    # A coarse span has 30 elements (3 per dropper interval of 5-6.5 m at <= 2.2 m).
    sn = both.model.support_nodes
    assert int(sn[1] - sn[0]) == 30 and int(sn[10] - sn[9]) == 120
    for bad, match in (({'window.tail_spans': -1}, 'tail_spans'),
                       ({'window.tail_spans': [1.5, 6]}, 'whole spans'),
                       ({'window.tail_element': 0.0}, 'tail_element')):
        with pytest.raises(ConfigError, match=match):
            load_catenary('en50318_reference', dict(ENDLESS, **bad))
