"""EN 50318:2002 reference case: the reference pantograph on the reference catenary.

The standard accepts a simulation method when, on its reference model (annex A), the
contact-force statistics over the evaluated spans, after a 20 Hz low-pass, fall inside
its ranges at 250 and 300 km/h. The ranges below are as reported in public sources for
EN 50318:2002 (table A.3); the standard's text was not available to check them.

Model: config/catenaries/en50318_reference.yaml (finite elements, fem.py) and
config/pantographs/en50318_reference.yaml (two masses, lumped.py), penalty contact of
50 kN/m, solved monolithically in one Newmark step (FemCatenary.coupled_step). The
train starts at rest-equilibrium on the first support and runs past the evaluated spans
(5 and 6) by one span so the zero-phase filter has no edge inside the window.
Statistics: panto_ros.physics.quality (Fm, s with n - 1, Fm +/- 3 s, min, max after a
4th-order zero-phase Butterworth at 20 Hz; loss of contact from the unfiltered force).
Uplift: the largest displacement of the contact wire at a steady arm inside the
window, from its static position (a real displacement, not force / stiffness).
"""

from __future__ import annotations

import numpy as np

from panto_ros.validation import Case, Check

#: EN 50318:2002 acceptance ranges, as reported in public sources.
RANGES = {
    250: {'fm': (110.0, 120.0), 's': (26.0, 31.0), 'stat_max': (190.0, 210.0),
          'stat_min': (20.0, 40.0), 'max': (175.0, 210.0), 'min': (50.0, 75.0),
          'uplift': (48.0, 55.0), 'loss_of_contact': (0.0, 0.0)},
    300: {'fm': (110.0, 120.0), 's': (32.0, 40.0), 'stat_max': (210.0, 230.0),
          'stat_min': (-5.0, 20.0), 'max': (190.0, 225.0), 'min': (30.0, 55.0),
          'uplift': (55.0, 65.0), 'loss_of_contact': (0.0, 0.0)},
}
UNITS = {'fm': 'N', 's': 'N', 'stat_max': 'N', 'stat_min': 'N', 'max': 'N', 'min': 'N',
         'uplift': 'mm', 'loss_of_contact': '%'}
FILTER_HZ = 20.0
DT = 1e-3


def simulate(speed_kmh: float, *, dt: float = DT, overrides: dict | None = None,
             catenary: str = 'en50318_reference', pantograph: str = 'en50318_reference'):
    """Run the reference case monolithically; return (catenary, time histories)."""
    from panto_ros.config import load_catenary, load_pantograph
    from panto_ros.physics.catenary.fem import one_blas_thread, run_coupled
    cat = load_catenary(catenary, overrides)
    panto = load_pantograph(pantograph)
    lo, hi = cat.evaluation_window()
    x1 = min(cat.length, hi + cat.span)
    with one_blas_thread():  # many small banded solves: one BLAS thread is fastest
        hist = run_coupled(cat, panto, speed=speed_kmh / 3.6, dt=dt, x0=0.0, x1=x1)
    return cat, hist


def statistics(cat, hist, filter_hz: float = FILTER_HZ) -> dict:
    """Return the eight EN 50318 quantities of a run (N, mm, %)."""
    from panto_ros.physics import quality
    window = cat.evaluation_window()
    rep = quality.compute(hist['force'], hist['position'], time=hist['time'],
                          filter_hz=filter_hz, fs=1.0 / hist['dt'], window=window)
    sx = hist['support_x']
    sel = (sx >= window[0]) & (sx <= window[1])
    uplift = 1e3 * float(np.max(hist['uplift'][:, sel]))
    return {'fm': rep.fm, 's': rep.s, 'stat_max': rep.stat_max, 'stat_min': rep.stat_min,
            'max': rep.max, 'min': rep.min, 'uplift': uplift,
            'loss_of_contact': rep.loss_of_contact_percent}


def _case(speed: int) -> Case:
    def run() -> list[Check]:
        cat, hist = simulate(speed)
        stats = statistics(cat, hist)
        lo, hi = cat.evaluation_window()
        note = (f'FE {cat.element_length:g} m elements, Newmark dt {DT * 1e3:g} ms, '
                f'monolithic contact; {FILTER_HZ:g} Hz zero-phase Butterworth; '
                f'{lo:g}-{hi:g} m')
        return [Check(f'en50318/{speed}/{q}', RANGES[speed][q], float(stats[q]),
                      note=f'{UNITS[q]}; {note}') for q in RANGES[speed]]
    return Case(f'en50318/{speed}', run,
                description=f'EN 50318 reference pantograph on the reference catenary at '
                            f'{speed} km/h: contact-force statistics against the ranges',
                tags=['en50318', 'fem'])


#: The line a long realtime run steps: the reference line's spans repeated without end,
#: as the moving FE window with absorbing ends (catenary.window) that ``panto run`` uses.
WINDOW_OVERRIDES = {'line.repeat': True}


def simulate_window(speed_kmh: float, *, dt: float = DT):
    """Run the reference case on the moving window; return (reference line, histories).

    The window runs the same coupled Newmark step over the same 0.5 m mesh as the fixed
    line, on the endless line of the reference spans (its rear anchored at the first
    support until it moves, its front open, with its absorbing layer and tail). It is
    judged over the reference line's evaluated spans, 240-360 m, from the same start.
    The default window (26 spans with its tails) first moves at 720 m, so over these
    420 m it differs from the fixed line by its open front end alone: the fixed line's
    anchor at 600 m against the endless line's waves leaving through the layer.
    """
    from panto_ros.config import load_catenary, load_pantograph
    from panto_ros.physics.catenary.fem import one_blas_thread
    from panto_ros.physics.simulation import simulate_monolithic
    fixed = load_catenary('en50318_reference')
    cat = load_catenary('en50318_reference', WINDOW_OVERRIDES)
    lo, hi = fixed.evaluation_window()
    with one_blas_thread():
        hist = simulate_monolithic(cat, load_pantograph('en50318_reference'),
                                   speed=speed_kmh / 3.6, dt=dt, x0=0.0, x1=hi + fixed.span)
    return fixed, hist, cat


def _window_case(speed: int) -> Case:
    def run() -> list[Check]:
        fixed, hist, cat = simulate_window(speed)
        stats = statistics(fixed, hist)
        lo, hi = fixed.evaluation_window()
        note = (f'moving FE window ({cat.fe.n_spans} spans, {cat.shifts} moves, open front '
                f'end), endless line, dt {DT * 1e3:g} ms; {FILTER_HZ:g} Hz; {lo:g}-{hi:g} m')
        return [Check(f'en50318_window/{speed}/{q}', RANGES[speed][q], float(stats[q]),
                      note=f'{UNITS[q]}; {note}') for q in RANGES[speed]]
    return Case(f'en50318_window/{speed}', run,
                description=f'EN 50318 reference case at {speed} km/h computed from the moving '
                            'FE window on the endless line (the realtime catenary)',
                tags=['en50318', 'fem', 'window'])


CASES = [_case(250), _case(300), _window_case(250), _window_case(300)]
