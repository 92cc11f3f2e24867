"""Paper 000 (Cartesian metro pantograph): kinematics, statics, dynamics, frequency sweep.

Model: config ``metro_multibody`` (:mod:`panto_ros.physics.pantograph.multibody`),
Table 2 read as in seeds/NOTES.md. Every input is the paper's (or a stated
assumption in the config's ``source``); nothing is fitted to the printed results.
"""

from __future__ import annotations

from functools import lru_cache
import math

import numpy as np

from panto_ros.config import load_pantograph
from panto_ros.physics import frf
from panto_ros.validation import Case, Check
from panto_ros.validation import metro_analyses as mb

CONFIG = 'metro_multibody'

S_CURVE_EXPLAINED = (
    'Table 2 prints whole millimetres; the amplitude moves 1.5-2.6 mm per mm of l1, l2, '
    'd2, d4 or d5 (NOTES.md), which covers the gap')

STATICS_EXPLAINED = (
    "not reachable from the paper's own tables (NOTES.md, independent rebuild: a1 "
    '6700-7200, a2 24, a3 -460 to -920). a2 is fixed by geometry, (dy4/dtheta)/d6 = '
    '2.97-3.2 m / 0.125 m; 16.8 would need a lever of about 180 mm. With the Table 3 '
    'masses the required |f0| falls with height (gravity moment and lever both fall), so '
    "a3 has the opposite sign to the paper's 1400")

FRF_EXPLAINED = (
    "the paper's single 7.6 Hz is the whole pantograph (frame about 7.0 kg referred to "
    'the head plus the 15.03 kg panhead) bouncing on k0 = 50 kN/m with the suspension '
    'rigid (row "rigid-suspension bounce"); with its own k1 = 30 kN/m suspension the model '
    'has two resonances on the exciter spring, as the independent rebuild in NOTES.md '
    'finds (about 6.8 and 14.0 Hz)')


@lru_cache(maxsize=None)
def _model(formulation: str = 'reduced'):
    return load_pantograph(CONFIG, {'formulation': formulation})


def run_kinematics() -> list[Check]:
    """S-shaped panhead path at 1 deg/s (Fig. 5): amplitude of the horizontal swing."""
    k = mb.kinematics(_model(), omega_deg=1.0, t_end=45.0, dt=0.25)
    turning = ', '.join(f'{x * 1e3:.2f} mm at {d:.2f} deg'
                        for x, d in zip(k['turning_x'], k['turning_deg']))
    shape = 'fall-rise-fall' if (len(k['turning_x']) == 2
                                 and k['turning_x'][0] < k['x4'][0]
                                 and k['x4'][-1] < k['turning_x'][1]) else 'not an S'
    return [
        Check('metro/kinematics: S-curve horizontal amplitude (mm)', 29.37,
              k['s_amplitude'] * 1e3, rel_tol=0.10, explained=S_CURVE_EXPLAINED,
              note=f'{shape}; turning points {turning}; max |Phi| '
                   f'{np.max(k["residual"]):.1e}'),
        Check('metro/kinematics: turning points of the panhead x (S shape)', 2.0,
              float(len(k['turning_x'])), abs_tol=0.0, note=shape),
    ]


def run_statics() -> list[Check]:
    """Eq. (30) fitted to the LU-partition statics every 0.1 m over 0.4-1.4 m."""
    m = _model()
    fit = mb.statics_fit(m, forces=(70.0, 110.0, 150.0), datum='panhead')
    lo = mb.statics_lu(m, 0.4, 110.0)
    hi = mb.statics_lu(m, 1.4, 110.0)
    note = (f'fc = 70/110/150 N, ys = panhead height above the lower-arm pivot; f0(110 N) '
            f'= {lo["f0"]:.0f} N at 0.4 m, {hi["f0"]:.0f} N at 1.4 m; fit rms '
            f'{fit["rms_fit_error"]:.0f} N; independent coordinate of the LU partition: '
            f'{lo["independent"][0]}')
    return [
        Check('metro/statics: a1 (N)', 4782.0, fit['a1'], rel_tol=0.10,
              explained=STATICS_EXPLAINED, note=note),
        Check('metro/statics: a2 (-)', 16.8, fit['a2'], rel_tol=0.10,
              explained=STATICS_EXPLAINED),
        Check('metro/statics: a3 (N/m)', 1400.0, fit['a3'], rel_tol=0.10,
              explained=STATICS_EXPLAINED),
        Check('metro/statics: contact force as the eq. (28) multiplier minus the eq. (29) '
              'input (N)', 0.0, fit['max_multiplier_error'], abs_tol=1e-6,
              note='consistency of the two routes of eqs. (25)-(29)'),
    ]


def run_drift() -> list[Check]:
    """First-kind Lagrange equations (13)-(14), Baumgarte-stabilised, over the 10 s lift."""
    cart = _model('cartesian')
    red = _model('reduced')
    base = mb.step_lift(cart, project=False)
    proj = mb.step_lift(cart, project=True)
    ref = mb.step_lift(red)
    dth = float(np.max(np.abs(base['theta'] - ref['theta'])))
    dy = float(np.max(np.abs(base['y4'] - ref['y4'])))
    return [
        Check('metro/dynamics: constraint drift over 10 s, Baumgarte only (m)',
              (0.0, 1e-8), base['max_drift'],
              note=f'alpha = beta = {cart.alpha:g} 1/s, RK4 at 1 ms, step lift'),
        Check('metro/dynamics: constraint drift over 10 s, with projection (m)',
              (0.0, 1e-8), proj['max_drift'], note='largest |Phi| after a step, before '
                                                   'its projection'),
        Check('metro/dynamics: reduced vs Cartesian form, max |d theta| over 10 s (rad)',
              (0.0, 1e-8), dth, note=f'max |d y4| = {dy:.1e} m'),
    ]


def run_step_lift() -> list[Check]:
    """Step lift -8700 N for 5 s then -6500 N, free head, end stops (Fig. 7)."""
    m = _model()
    r = mb.step_lift(m)
    unstopped = load_pantograph(CONFIG, {'stops.upper_deg': 89.0, 'formulation': 'cartesian'})
    free = mb.step_lift(unstopped, t_end=3.0, record_every=5)
    # sensitivity to the assumed stop: a lower stop is struck earlier, at speed
    low = mb.step_lift(load_pantograph(CONFIG, {'stops.upper_deg': 40.0}), record_every=10)
    low_rms = {k: float(np.sqrt(np.mean(low[k] ** 2))) for k in ('upper_frame', 'panhead')}
    changed = np.nonzero(free['branch'] != free['branch'][0])[0]
    fold = float(free['t'][changed[0]]) if len(changed) else None
    rms = {k: float(np.sqrt(np.mean(r[k] ** 2)))
           for k in ('lower_arm', 'push_rod', 'upper_frame', 'panhead')}
    th = np.degrees(r['theta'])
    toggle = 54.5
    t5 = np.searchsorted(r['t'], 5.0)
    note = (f'rms vertical acceleration (m/s^2): panhead {rms["panhead"]:.2f}, upper frame '
            f'{rms["upper_frame"]:.2f}, lower arm {rms["lower_arm"]:.2f}, push rod '
            f'{rms["push_rod"]:.2f}; lift angle {th[t5 - 1]:.2f} deg at 5 s (upper stop '
            f'{math.degrees(m.theta_hi):g} deg), {th[-1]:.2f} deg at 10 s (the -6500 N '
            f'balance); panhead {r["y4"][-1]:.3f} m above the pivot at 10 s. The ranking '
            f'depends on the assumed stop: with it at 40 deg the frame strikes it at speed '
            f'and the upper frame leads (rms {low_rms["upper_frame"]:.2f} vs panhead '
            f'{low_rms["panhead"]:.2f} m/s^2), and after the switch to -6500 N the frame '
            f'stays on the stop')
    return [
        Check('metro/step lift: panhead / upper-frame rms acceleration (paper: panhead '
              'largest)', (1.0, math.inf), rms['panhead'] / rms['upper_frame'], note=note),
        Check('metro/step lift: upper frame / max(lower arm, push rod) rms acceleration '
              '(paper: arm and push rod very small)', (1.0, math.inf),
              rms['upper_frame'] / max(rms['lower_arm'], rms['push_rod'])),
        Check('metro/step lift: largest lift angle (deg), below the toggle', (0.0, toggle),
              float(np.max(th)), note='with the upper stop (an assumption, config source)'),
        Check('metro/step lift without the upper stop (Cartesian form): time the linkage '
              'passes its toggle at -8700 N (s)', (0.0, 5.0), fold,
              note=f'stop moved to 89 deg: the frame passes its balance point (about 53 deg '
                   f'at -8700 N), reaches {np.degrees(np.max(free["theta"])):.2f} deg and '
                   f'folds onto the other assembly branch, as NOTES.md finds; the reduced '
                   f'form cannot follow (the toggle is its partition singularity), one more '
                   f'reason for the stop'),
    ]


def run_frf() -> list[Check]:
    """0.01 m sine on body 5 at 1.4 m through k0, 0.1-20 Hz (Figs. 8-9)."""
    m = _model()
    res = frf.frequency_response(m, frf.default_grid(0.1, 20.0, 40), method='stepped-sine',
                                 amplitude=0.01, exciter_stiffness=m.extra['k0'])
    lin = frf.linear_peaks(m, m.extra['k0'])
    s = m.fk.solve(m.theta_work)
    m_eq = m.frame_mass(s)[0] / s['dg'][1] ** 2 + m.m[3]
    rigid = math.sqrt(m.extra['k0'] / m_eq) / (2 * math.pi)
    peaks = ', '.join(f'{f:.2f}' for f in res.peaks_hz)
    first = res.peaks_hz[0] if res.peaks_hz else None
    second = res.peaks_hz[1] if len(res.peaks_hz) > 1 else None
    return [
        Check('metro/sweep: first resonance of the panhead on the exciter (Hz)', 7.6, first,
              rel_tol=0.03, explained=FRF_EXPLAINED,
              note=f'resonances {peaks} Hz (stepped sine, 0.01 m, rational-fraction fit; damping '
                   f'{", ".join(f"{z:.3f}" for z in res.peak_damping)}); largest |T| at '
                   f'{", ".join(f"{f:.2f}" for f in res.peak_max_hz)} Hz; linearised '
                   f'{", ".join(f"{f:.2f}" for f in lin)} Hz'),
        Check('metro/sweep: rigid-suspension bounce sqrt(k0 / (frame mass at head + m4)) '
              '(Hz)', 7.6, rigid, rel_tol=0.03,
              note=f'{m_eq:.2f} kg = {m_eq - m.m[3]:.2f} kg frame at the head + '
                   f'{m.m[3]:.2f} kg panhead'),
        Check('metro/sweep: second resonance, time domain vs linearised (Hz)', lin[1], second,
              rel_tol=0.01, note='the head on its suspension against the frame'),
    ]


CASES = [
    Case('metro/kinematics', run_kinematics, 'S-shaped panhead path, Fig. 5', ['000']),
    Case('metro/statics', run_statics, 'lifting force formula, eq. (30), Fig. 6', ['000']),
    Case('metro/drift', run_drift, 'constraint drift of eqs. (13)-(14) over 10 s', ['000']),
    Case('metro/step_lift', run_step_lift, 'step lifting force, Fig. 7', ['000']),
    Case('metro/sweep', run_frf, 'amplitude-frequency response at 1.4 m, Figs. 8-9',
         ['000'], slow=True),
]
