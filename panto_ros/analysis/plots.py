"""PNG figures of an analysis, for reports (matplotlib, Agg backend: no display needed).

- ``contact_force.png``: contact force against distance (band of min-max per distance
  bin, filtered mean line), with supports and droppers marked, and a close-up of the
  first spans of the evaluation window at full resolution;
- ``panhead.png``: panhead displacement against distance, likewise;
- ``force_histogram.png``: distribution of the (filtered) force in the window;
- ``force_spectrum.png``: Welch PSD of the force, the dominant frequency named.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

MAX_MARKS = 300  # more support/dropper lines than this in view are not drawn


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def tiled(geometry: dict, lo: float, hi: float) -> dict:
    """Return ``geometry`` (LineGeometry.as_dict form) with its marks over [lo, hi] (m).

    An endless line lists one period of supports, droppers, sections and overlaps; a view
    of a long run needs them tiled at their track positions. A finite line is returned
    as it is.
    """
    period = geometry.get('period')
    if not period:
        return geometry
    from panto_ros.physics.catenary.base import LineGeometry, geometry_around
    one = LineGeometry(supports=list(geometry.get('supports') or []),
                       droppers=list(geometry.get('droppers') or []),
                       length=float(geometry.get('length') or period),
                       period=float(period),
                       sections=list(geometry.get('sections') or []),
                       overlaps=list(geometry.get('overlaps') or []))
    cut = geometry_around(one, lo, 0.0, hi - lo)
    return {**geometry, 'supports': cut.supports, 'droppers': cut.droppers,
            'sections': cut.sections, 'overlaps': cut.overlaps}


def _marks(ax, geometry: dict, lo: float, hi: float) -> list[str]:
    notes = []
    geometry = tiled(geometry, lo, hi)
    # Overlaps of tension sections (two contact wires), shaded.
    ovs = [o for o in geometry.get('overlaps') or [] if o['end'] > lo and o['start'] < hi]
    for i, o in enumerate(ovs):
        ax.axvspan(max(o['start'], lo), min(o['end'], hi), color='tab:orange', alpha=0.15,
                   lw=0, label='overlap' if i == 0 else None)
    for key, style, label in (('supports', dict(color='r', ls='--', lw=0.8), 'support'),
                              ('droppers', dict(color='tab:blue', ls=':', lw=0.6),
                               'dropper')):
        xs = np.asarray(geometry.get(key) or [], dtype=float)
        xs = xs[(xs >= lo) & (xs <= hi)]
        if xs.size == 0:
            continue
        if xs.size > MAX_MARKS:
            notes.append(f'{xs.size} {key} in view (not drawn)')
            continue
        for i, x in enumerate(xs):
            ax.axvline(x, label=label + 's' if i == 0 else None, **style)
    return notes


def _window(ax, window):
    if window:
        ax.axvspan(window[0], window[1], color='g', alpha=0.05, label='evaluation window')


def _against_distance(env, zoom, zoom_range, geometry, window, ylabel, title, scale=1.0,
                      mean_env=None, path=None):
    plt = _plt()
    fig, (ax, az) = plt.subplots(2, 1, figsize=(10, 7))
    if env['x'].size:
        ax.fill_between(env['x'], env['min'] * scale, env['max'] * scale, color='0.6',
                        alpha=0.6, lw=0, label='min-max per bin')
        m = mean_env if mean_env is not None else env
        ax.plot(m['x'], m['mean'] * scale, 'k-', lw=0.8,
                label='mean per bin' + (' (filtered)' if mean_env is not None else ''))
        lo, hi = float(env['x'].min()), float(env['x'].max())
        notes = _marks(ax, geometry, lo, hi)
        _window(ax, window)
        if notes:
            ax.text(0.01, 0.02, '; '.join(notes), transform=ax.transAxes, fontsize=7)
    ax.set_xlabel('distance along the track (m)')
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc='upper right')
    zx, zy = zoom
    if zx.size:
        az.plot(zx, zy * scale, 'k-', lw=0.7)
        _marks(az, geometry, zoom_range[0], zoom_range[1])
        az.set_xlim(*zoom_range)
        handles, labels = az.get_legend_handles_labels()
        if handles:
            az.legend(fontsize=7, loc='upper right')
    az.set_title(f'close-up {zoom_range[0]:g} - {zoom_range[1]:g} m (every sample)',
                 fontsize=9)
    az.set_xlabel('distance along the track (m)')
    az.set_ylabel(ylabel)
    for a in (ax, az):
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(data: dict, folder: str | os.PathLike, title: str = '') -> list[str]:
    """Write the figures into ``folder``; return the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    rep = data['report']
    geo = data['geometry'] or {}
    filt = f'{data["filter_hz"]:g} Hz low-pass' if data['filter_hz'] else 'unfiltered'
    written = []
    path = folder / 'contact_force.png'
    _against_distance(data['force'], data['zoom_force'], data['zoom_range'], geo,
                      data['window'], 'contact force (N)',
                      f'{title} contact force: Fm {rep.fm:.1f} N, s {rep.s:.1f} N ({filt})',
                      mean_env=data['force_filtered'], path=path)
    written.append(str(path))
    if data['head']['x'].size:
        path = folder / 'panhead.png'
        _against_distance(data['head'], data['zoom_head'], data['zoom_range'], geo,
                          data['window'], 'panhead displacement (mm)',
                          f'{title} panhead displacement', scale=1e3, path=path)
        written.append(str(path))
    written.append(_histogram(plt, data, folder / 'force_histogram.png', title, filt))
    written.append(_spectrum(plt, data, folder / 'force_spectrum.png', title))
    return written


def _histogram(plt, data: dict, path: Path, title: str, filt: str) -> str:
    """Write the force distribution in the window, Fm, s and the extremes marked."""
    rep = data['report']
    edges, counts = data['hist']
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if counts.size:
        ax.bar(edges[:-1], counts / max(counts.sum(), 1) * 100, width=np.diff(edges),
               align='edge', color='0.5', edgecolor='0.3', lw=0.3)
        for x, style, label in ((rep.fm, 'k-', f'Fm {rep.fm:.1f} N'),
                                (rep.fm - rep.s, 'k--', f'Fm +/- s ({rep.s:.1f} N)'),
                                (rep.fm + rep.s, 'k--', None),
                                (rep.min, 'b:', f'min {rep.min:.1f} N'),
                                (rep.max, 'r:', f'max {rep.max:.1f} N')):
            ax.axvline(x, color=style[0], ls=style[1:], label=label)
        ax.legend(fontsize=8)
    ax.set_xlabel('contact force (N)')
    ax.set_ylabel('share of samples (%)')
    ax.set_title(f'{title} force distribution in the evaluation window ({filt})', fontsize=10)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _spectrum(plt, data: dict, path: Path, title: str) -> str:
    """Write the Welch spectrum of the raw force, its dominant frequency named."""
    freqs, psd = data['spectrum']
    fig, ax = plt.subplots(figsize=(7, 4.5))
    f_dom = data['f_dom']
    if freqs.size > 2:
        top = min(freqs[-1], max(50.0, 3 * f_dom if np.isfinite(f_dom) else 50.0))
        keep = (freqs > 0) & (freqs <= top)
        ax.semilogy(freqs[keep], psd[keep], 'k-', lw=0.8)
        if np.isfinite(f_dom):
            ax.axvline(f_dom, color='r', ls='--', lw=0.8)
            ax.annotate(f'{f_dom:.2f} Hz', (f_dom, psd[np.argmin(np.abs(freqs - f_dom))]),
                        textcoords='offset points', xytext=(8, 0), color='r')
    ax.set_xlabel('frequency (Hz)')
    ax.set_ylabel('PSD of the contact force (N^2/Hz)')
    dom = f'{f_dom:.2f} Hz' if np.isfinite(f_dom) else 'n/a'
    ax.set_title(f'{title} force spectrum (raw, Welch): dominant frequency {dom}',
                 fontsize=10)
    ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def require_matplotlib(option: str) -> None:
    """Fail early, before any work, when the plotting library is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        from panto_ros.physics.params import ConfigError
        raise ConfigError(f'{option} needs matplotlib: pip install "panto_ros[plot]" '
                          f'(or pip install matplotlib)') from None


def force_plot(result, geometry: dict, path: str | os.PathLike, title: str = '',
               filter_hz: float | None = None, window=None) -> str:
    """Plot a run's contact force against distance (``panto simulate --plot``).

    ``geometry`` is the line's geometry around the run (LineGeometry.as_dict form):
    supports are marked and overlaps shaded; ``window`` the evaluation window (shaded).
    A run on a line with overlaps (``wire_forces``) adds each wire's force, and the
    first overlap inside the window (else the run's first) close up: each wire's height
    and the panhead's at the contact point.
    """
    from panto_ros.physics import quality
    plt = _plt()
    x, f = result.position, result.force
    wired = result.wire_forces is not None
    fig, axes = plt.subplots(3 if wired else 1, 1, figsize=(11, 10 if wired else 4),
                             squeeze=False)
    ax = axes[0, 0]
    ax.plot(x, f, color='0.6', lw=0.5, label='contact force')
    if filter_hz:
        ax.plot(x, quality.lowpass(f, 1.0 / result.dt, filter_hz), 'k-', lw=0.8,
                label=f'{filter_hz:g} Hz low-pass')
    lo, hi = float(x.min()), float(x.max())
    notes = _marks(ax, {k: v for k, v in geometry.items() if k != 'droppers'}, lo, hi)
    _window(ax, window)
    ax.set_ylabel('contact force (N)')
    ax.set_title(title, fontsize=10)
    if notes:
        ax.text(0.01, 0.02, '; '.join(notes), transform=ax.transAxes, fontsize=7)
    ax.set_xlim(lo, hi)
    ax.set_xlabel('distance along the track (m)')
    if wired:
        _wire_panels(result, geometry, axes[1, 0], axes[2, 0], lo, hi, window)
    for a in axes[:, 0]:
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7, loc='upper right')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _wire_panels(result, geometry, aw, az, lo, hi, window) -> None:
    """Each wire's force, and a close-up of one overlap's wire and panhead heights."""
    x = result.position
    for i in range(result.wire_forces.shape[1]):
        aw.plot(x, result.wire_forces[:, i], lw=0.6, label=f'wire {i + 1}')
    _marks(aw, {'overlaps': geometry.get('overlaps'), 'supports': geometry.get('supports')},
           lo, hi)
    aw.set_ylabel("each wire's force (N), unfiltered")
    aw.set_xlim(lo, hi)
    aw.set_xlabel('distance along the track (m)')
    ovs = [o for o in geometry.get('overlaps') or [] if o['start'] >= lo and o['end'] <= hi]
    inside = [o for o in ovs if window and o['start'] >= window[0] and o['end'] <= window[1]]
    if inside or ovs:
        o = (inside or ovs)[0]
        a, b = o['start'] - 30.0, o['end'] + 30.0
        m = (x >= a) & (x <= b)
        for i in range(result.wire_heights.shape[1]):
            az.plot(x[m], 1e3 * result.wire_heights[m, i], lw=0.8, label=f'wire {i + 1}')
        az.plot(x[m], 1e3 * result.head_z[m], 'k-', lw=0.6, label='panhead')
        _marks(az, {'overlaps': [o], 'supports': geometry.get('supports')}, a, b)
        az.set_xlim(a, b)
        az.set_ylim(-20.0, 250.0)   # the transfer, not the wires' climb to their anchors
        az.set_ylabel('height above nominal (mm)')
        az.set_xlabel('distance along the track (m)')
        az.set_title(f'close-up of the overlap {o["start"]:g}-{o["end"]:g} m: wire and '
                     'panhead heights at the contact point', fontsize=9)
