"""``panto frf``: panhead frequency response of any pantograph model on an exciter.

A displacement-driven exciter attached to the contact point through a spring (see
:mod:`panto_ros.physics.frf`): receptance, apparent mass and the head's transmissibility
over 0.1-20 Hz, with the resonances on the exciter spring and the free pantograph's
natural frequencies. Exact for a linear model; a stepped sine in time, as a rig
measures it, for a non-linear one (``--method`` chooses).
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from panto_ros.config import load_pantograph
from panto_ros.physics import frf


def add_arguments(parser) -> None:
    """Add the ``frf`` options."""
    parser.add_argument('--pantograph', required=True, metavar='NAME',
                        help='pantograph config name or YAML path')
    parser.add_argument('--json', action='store_true', help='print the result as JSON')
    parser.add_argument('--method', choices=frf.METHODS, default='auto',
                        help='exact: harmonic solution of the linear(ised) model; '
                             'stepped-sine: time integration as a rig measures it; auto '
                             '(default): exact when the model is linear')
    parser.add_argument('--plot', metavar='FILE', help='write a Bode-style plot (PNG/PDF/SVG)')
    parser.add_argument('--amplitude', type=float, default=0.01, metavar='M',
                        help='exciter displacement amplitude (m, default 0.01 as paper 000)')
    parser.add_argument('--exciter-stiffness', type=float,
                        default=frf.DEFAULT_EXCITER_STIFFNESS, metavar='N_PER_M',
                        help='spring between exciter and contact point (default 50000)')
    parser.add_argument('--fmin', type=float, default=0.1, help='lowest frequency (Hz)')
    parser.add_argument('--fmax', type=float, default=20.0, help='highest frequency (Hz)')
    parser.add_argument('--points', type=int, default=60,
                        help='log-spaced frequencies (default 60)')
    parser.add_argument('--dt', type=float, default=1e-3,
                        help='stepped sine: largest time step (s)')
    parser.add_argument('--settle-tol', type=float, default=1e-3, metavar='REL',
                        help='stepped sine: dwell until the response changes less than '
                             'this between 0.5 s windows (default 1e-3)')
    parser.add_argument('--max-dwell', type=float, default=30.0, metavar='S',
                        help='stepped sine: give up settling a frequency after this long '
                             '(simulated s, default 30)')
    parser.add_argument('--no-refine', action='store_true',
                        help='stepped sine: place the peaks by a parabola on the grid '
                             'instead of measuring across each and fitting a mode')


def run(args) -> int:
    """Run the sweep and print or plot it."""
    if not 0 < args.fmin < args.fmax:
        print('panto frf: need 0 < --fmin < --fmax', file=sys.stderr)
        return 2
    if args.points < 3:
        print('panto frf: need --points >= 3', file=sys.stderr)
        return 2
    for name in ('amplitude', 'exciter_stiffness', 'dt', 'settle_tol', 'max_dwell'):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            print(f'panto frf: --{name.replace("_", "-")} must be a positive number, '
                  f'got {value:g}', file=sys.stderr)
            return 2
    model = load_pantograph(args.pantograph)
    freqs = frf.default_grid(args.fmin, args.fmax, args.points)
    try:
        res = frf.frequency_response(model, freqs, method=args.method,
                                     amplitude=args.amplitude,
                                     exciter_stiffness=args.exciter_stiffness,
                                     refine=not args.no_refine, dt_max=args.dt,
                                     settle_tol=args.settle_tol, max_dwell=args.max_dwell)
    except ValueError as exc:
        print(f'panto frf: {args.pantograph}: {exc}', file=sys.stderr)
        return 2
    out = res.as_dict()
    out['pantograph'] = args.pantograph
    try:
        m, _, k, head, _ = frf.linear_system(model, args.exciter_stiffness)
        out['linear_peaks_hz'] = [round(f, 4) for f in frf.linear_peaks(
            exciter_stiffness=args.exciter_stiffness, mck=(m, None, k), head=head)]
    except (ValueError, np.linalg.LinAlgError):
        out['linear_peaks_hz'] = None
    if args.plot:
        _plot(res, args.plot, args.pantograph)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f'panhead frequency response of {args.pantograph}: {res.method}')
    if res.unsettled_hz:
        print(f'NOT SETTLED within {args.max_dwell:g} s at {len(res.unsettled_hz)} of '
              f'{len(res.freqs)} frequencies (marked * below; left out of the peaks): '
              + ', '.join(f'{f:.3g}' for f in res.unsettled_hz))
    print('resonances with the head on the exciter (Hz): '
          + (', '.join(f'{f:.3f}' for f in res.peaks_hz) or 'none found')
          + ('  (damping ratio ' + ', '.join(f'{z:.3f}' for z in res.peak_damping) + ')'
             if res.peaks_hz else ''))
    print('frequencies of the largest |Z_head / Z_exciter| (Hz): '
          + (', '.join(f'{f:.3f}' for f in res.peak_max_hz) or 'none found'))
    if out['linear_peaks_hz'] is not None:
        print('eigenfrequencies of the linearised model with the exciter spring (Hz): '
              + ', '.join(f'{f:.3f}' for f in out['linear_peaks_hz']))
    print('peaks of the receptance |Z_head / F| (Hz): '
          + (', '.join(f'{f:.3f}' for f in res.receptance_peaks_hz) or 'none found'))
    print(f'{"f (Hz)":>8} {"|T| (-)":>9} {"|H| (m/N)":>11} {"phase H":>8} {"|M_app| (kg)":>12}')
    for f, t, h, m, ok in zip(res.freqs, res.transmissibility, res.receptance,
                              res.apparent_mass, res.settled):
        print(f'{f:8.3f} {abs(t):9.4f} {abs(h):11.3e} {np.degrees(np.angle(h)):8.1f} '
              f'{abs(m):12.2f}' + ('' if ok else ' *'))
    if args.plot:
        print(f'plot written to {args.plot}')
    return 0


def _plot(res, path, title) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(7, 9), sharex=True)
    ax[0].loglog(res.freqs, np.abs(res.transmissibility), '.-')
    for f in res.peaks_hz:
        ax[0].axvline(f, color='r', lw=0.8, ls='--')
        ax[0].annotate(f'{f:.2f} Hz', (f, ax[0].get_ylim()[1]), fontsize=8, va='top')
    ax[0].set_ylabel('|z_head / z_exciter|')
    ax[1].loglog(res.freqs, np.abs(res.receptance), '.-')
    ax[1].set_ylabel('receptance |z/F| (m/N)')
    ax[2].loglog(res.freqs, np.abs(res.apparent_mass), '.-')
    ax[2].set_ylabel('apparent mass (kg)')
    ax[2].set_xlabel('frequency (Hz)')
    bad = ~np.asarray(res.settled, dtype=bool)
    if bad.any():
        for a, y in zip(ax, (res.transmissibility, res.receptance, res.apparent_mass)):
            a.loglog(res.freqs[bad], np.abs(y[bad]), 'rx', label='not settled')
        ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(True, which='both', alpha=0.3)
    import textwrap
    fig.suptitle(textwrap.fill(f'{title}: {res.method}', 110), fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
