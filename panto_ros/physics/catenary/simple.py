"""The simple catenary: a point stiffness varying along the spans, with wave damping.

The fast line for the first end-to-end loop and for parameter studies. The wire at the
contact point is a spring k(x) in parallel with a dashpot c:

    c u' + k(x) u = F,    wire height = z0(x) + u

- Stiffness (the classical span-periodic form): k(x) = k0 (1 - a cos(2 pi x / L)) with
  x measured from mid-span, i.e. k0 (1 + a cos(2 pi s / L)) with s from the support,
  so the line is stiffest at the supports. An optional dropper-scale term adds
  k0 b cos(2 pi (s - s_d) / d) for droppers every d from s_d.
- Damping: a taut string seen at a point radiates waves both ways, so its point
  impedance is the dashpot c = 2 sqrt(T rho) (wave theory of the tensioned string:
  impedance sqrt(T rho) per side). With the contact wire's tension and mass per length
  this gives the energy the line carries away from the contact.
- Presag: z0(s) = -4 p s (L - s) / L^2 lowers the unloaded wire by p at mid-span.
- Irregularity (optional): a seeded, band-limited random vertical profile of the
  contact wire or conductor rail (wear, clamps, installation tolerances): a sum of
  cosines with random phases at wavelengths spread evenly in log scale between two
  bounds. Amplitudes follow either a flat spectrum scaled to a given r.m.s.
  (``spectrum: flat``) or the German high-speed vertical-profile PSD, low-interference
  class, S(W) = A W_c^2 / ((W^2 + W_r^2)(W^2 + W_c^2)) with A = 4.032e-7 m rad,
  W_c = 0.8246 rad/m, W_r = 0.0206 rad/m (``spectrum: german_low``; as tabulated in
  W. Zhai, Vehicle-Track Coupled Dynamics, 2020, ch. 3), each component carrying
  sqrt(2 S dW). It is the broadband excitation that parameter studies need.

- Sections (``line.sections``): the line is a sequence of sections, each with its own
  span, number of spans, k0, a, damping, presag and dropper term, following each other
  along the track (and repeating as a whole with ``line.repeat``). Within a section
  the formulas above hold with s from its own supports; a section boundary is a
  support of both. The point model has no overlap span, so at a boundary k(x) steps
  from the ending section's support stiffness to the next one's (continuous when
  they have the same k0 (1 + a)), and the damping steps likewise; the height stays
  continuous (presag is zero at every support) and the wire state u carries over, but
  its rate (F - k u) / c steps with k, so the contact force steps in one tick (+6 N
  at 250 km/h for the +14.5 % of config/catenaries/simple_sections.yaml).
  The irregularity is a property of the whole line (a function of the track position).

The first-order wire equation is integrated exactly over a step with the force held,
so the line is unconditionally stable at any tick. The default config derives k0 and
a from the tensioned-string estimate of a stitched catenary; see its ``source:``.
"""

from __future__ import annotations

import math

import numpy as np

from panto_ros.physics.catenary.base import Catenary, LineGeometry, SectionTable, read_sections
from panto_ros.physics.params import ConfigError, ParamReader


class SimpleCatenary(Catenary):
    """Span-periodic point stiffness with string wave damping and presag."""

    SHALLOW_SNAPSHOT = True  # its state is reassigned at each step (tested)

    multi_contact = True

    def __init__(self, *, span: float, n_spans: int, k0: float, variation: float,
                 damping: float, presag: float = 0.0, dropper_spacing: float = 0.0,
                 dropper_offset: float = 0.0, dropper_variation: float = 0.0,
                 nominal_height: float = 5.3, evaluation_spans: tuple[int, int] | None = None,
                 irregularity: dict | None = None, repeat: bool = False, name: str = '',
                 sections: list[tuple[str, 'SimpleCatenary']] | None = None):
        if not span > 0:
            raise ValueError(f'span must be > 0, got {span!r}')
        if n_spans < 1:
            raise ValueError(f'n_spans must be >= 1, got {n_spans!r}')
        if not k0 > 0:
            raise ValueError(f'k0 must be > 0, got {k0!r}')
        if not 0 <= abs(variation) + abs(dropper_variation) < 1:
            raise ValueError('variation + dropper_variation must stay below 1 so the '
                             'stiffness remains positive')
        if not damping > 0:
            raise ValueError(f'damping must be > 0, got {damping!r}')
        self.span = float(span)
        self.n_spans = int(n_spans)
        self.k0 = float(k0)
        self.variation = float(variation)
        self.damping = float(damping)
        self.presag = float(presag)
        self.dropper_spacing = float(dropper_spacing)
        self.dropper_offset = float(dropper_offset)
        self.dropper_variation = float(dropper_variation)
        self.nominal_height = float(nominal_height)
        self.evaluation_spans = evaluation_spans
        self.name = name
        self.repeat = bool(repeat)
        self._irr = None
        if irregularity:
            self._irr = _irregularity(**irregularity)
        self._x = 0.0
        self._u = 0.0
        self._v = 0.0
        self._points = None
        self._hx = math.nan   # the position whose unloaded height is kept (_height)
        self._hz = 0.0
        # A line of sections: (name, line of one section) in track order; the keywords
        # above are then the config's base values, the sections' are what runs.
        self.sections = list(sections) if sections else None
        self._table = None
        if self.sections:
            self._table = SectionTable([c.span * c.n_spans for _, c in self.sections],
                                       self.repeat)
            n = sum(c.n_spans for _, c in self.sections)
            if evaluation_spans is not None and not self.repeat and evaluation_spans[1] > n:
                raise ValueError(f'evaluation_spans {list(evaluation_spans)} past the '
                                 f"line's {n} spans")

    @classmethod
    def from_params(cls, p: ParamReader, name: str = '') -> 'SimpleCatenary':
        """Build from a config's ``parameters`` mapping (``line.sections``: see the module)."""
        repeat, secs = read_sections(p)
        span = p.number('span', positive=True)
        n_spans = p.integer('n_spans', minimum=1)
        k0 = p.number('k0', positive=True)
        variation = p.number('variation', minimum=0.0, maximum=0.95)
        if p.has('damping'):
            damping = p.number('damping', positive=True)
            p.has('wire_tension')  # informative when damping is given directly
            p.has('wire_mass')
        else:
            tension = p.number('wire_tension', positive=True)
            rho = p.number('wire_mass', positive=True)
            damping = 2.0 * math.sqrt(tension * rho)
        presag = p.number('presag', 0.0, nonneg=True)
        d = p.section('droppers', {})
        spacing = d.number('spacing', 0.0, nonneg=True)
        offset = d.number('offset', 0.0, nonneg=True)
        dvar = d.number('variation', 0.0, minimum=0.0, maximum=0.95)
        d.done()
        height = p.number('nominal_height', 5.3, positive=True)
        irr = None
        if p.has('irregularity'):
            r = p.section('irregularity')
            spectrum = r.string('spectrum', 'flat', choices=SPECTRA)
            # A flat spectrum is defined by its rms; the PSD defines its own.
            irr = {'spectrum': spectrum,
                   'rms': r.number('rms', nonneg=True) if spectrum == 'flat' else None,
                   'min_wavelength': r.number('min_wavelength', positive=True),
                   'max_wavelength': r.number('max_wavelength', positive=True),
                   'components': r.integer('components', 64, minimum=1, maximum=4096),
                   'seed': r.integer('seed', 0, minimum=0)}
            r.done()
            if irr['min_wavelength'] >= irr['max_wavelength']:
                raise ConfigError(f'{r.where}: min_wavelength must be below max_wavelength')
        window = None
        if p.has('evaluation_spans'):
            ev = p.vector('evaluation_spans', length=2, minimum=0)
            window = (int(ev[0]), int(ev[1]))
        sections = None
        if secs is not None:
            sections = []
            for sec_name, sp in secs:
                sections.append((sec_name, cls.from_params(sp, f'{name}: {sec_name}')))
                sp.done()
        try:
            return cls(span=span, n_spans=n_spans, k0=k0, variation=variation,
                       damping=damping, presag=presag, dropper_spacing=spacing,
                       dropper_offset=offset, dropper_variation=dvar, nominal_height=height,
                       evaluation_spans=window, irregularity=irr, repeat=repeat, name=name,
                       sections=sections)
        except ValueError as e:
            raise ConfigError(f'{p.where}: {e}') from None

    @property
    def length(self) -> float:
        """Total length of the line (m); infinite when the spans repeat (``line.repeat``)."""
        if self.repeat:
            return math.inf
        return self._table.period if self._table else self.span * self.n_spans

    def _at(self, x: float) -> tuple['SimpleCatenary', float]:
        """Return the line of one section at ``x`` and ``x`` from its span's support."""
        if self._table is None:
            return self, x % self.span
        i, xs = self._table.locate(x)
        c = self.sections[i][1]
        return c, xs % c.span

    def _span_stiffness(self, s: float) -> float:
        """Return this section's k at ``s`` from a support (N/m)."""
        k = 1.0 + self.variation * math.cos(2 * math.pi * s / self.span)
        if self.dropper_spacing > 0 and self.dropper_variation:
            k += self.dropper_variation * math.cos(
                2 * math.pi * (s - self.dropper_offset) / self.dropper_spacing)
        return self.k0 * k

    def stiffness(self, x: float) -> float:
        """Point stiffness k(x) (N/m) at track position ``x``."""
        c, s = self._at(x)
        return c._span_stiffness(s)

    def damping_at(self, x: float) -> float:
        """Dashpot c (N s/m) of the section at track position ``x``."""
        return self._at(x)[0].damping

    def section_at(self, x: float) -> str:
        """Name of the section at track position ``x`` ('' for a line of one section)."""
        return '' if self._table is None else self.sections[self._table.locate(x)[0]][0]

    def unloaded_height(self, x: float) -> float:
        """Design height z0(x) of the unloaded wire (presag), m."""
        c, s = self._at(x)
        z = -4.0 * c.presag * s * (c.span - s) / c.span ** 2
        if self._irr is not None:
            k, phase, amp = self._irr
            z += float(amp @ np.cos(k * x + phase))
        return z

    def geometry(self) -> LineGeometry:
        """Supports at every span boundary; droppers where the dropper term places them.

        A line of sections lists every section once (its supports, droppers and
        ``sections``); an endless one has the sequence as its period.
        """
        if self._table is not None:
            sup, drp, secs = [0.0], [], []
            for (name, c), x0, ln in zip(self.sections, self._table.starts,
                                         self._table.lengths):
                g = c.geometry()
                sup += [x0 + s for s in g.supports[1:]]
                drp += [x0 + d for d in g.droppers]
                secs.append({'name': name, 'start': x0, 'end': x0 + ln, 'span': c.span,
                             'n_spans': c.n_spans})
            P = self._table.period
            return LineGeometry(supports=sup, droppers=drp, length=P,
                                nominal_height=self.nominal_height,
                                period=P if self.repeat else None, sections=secs)
        n = 1 if self.repeat else self.n_spans
        supports = [i * self.span for i in range(n + 1)]
        droppers = []
        if self.dropper_spacing > 0:
            for i in range(n):
                s = self.dropper_offset
                while s < self.span - 1e-9:
                    if s > 1e-9:
                        droppers.append(i * self.span + s)
                    s += self.dropper_spacing
        return LineGeometry(supports=supports, droppers=droppers, length=n * self.span,
                            nominal_height=self.nominal_height,
                            period=self.span if self.repeat else None)

    def reset(self, x0: float, static_force: float) -> None:
        """Start at rest with the static deflection under ``static_force``."""
        self._x = float(x0)
        self._u = static_force / self.stiffness(x0)
        self._v = 0.0

    def _height(self, x: float) -> float:
        """Return ``unloaded_height(x)``, kept for the last ``x`` (a tick asks three times)."""
        if x != self._hx:
            self._hx, self._hz = x, self.unloaded_height(x)
        return self._hz

    def wire(self) -> tuple[float, float]:
        """Wire height and velocity at the contact point."""
        return self._height(self._x) + self._u, self._v

    def step(self, dt: float, x_next: float, force: float) -> None:
        """Exact solution of c u' + k u = F over dt with k taken at the step's midpoint."""
        x_mid = 0.5 * (self._x + x_next)
        c, s = self._at(x_mid)
        k = c._span_stiffness(s)
        damping = c.damping
        u_inf = force / k
        decay = math.exp(-k * dt / damping)
        u_new = u_inf + (self._u - u_inf) * decay
        z_old = self._height(self._x) + self._u
        z_new = self._height(x_next) + u_new
        # Report the velocity of the wire height at the contact point, including the
        # slope of the presag the point travels over, so extrapolation is consistent.
        self._v = (force - k * u_new) / damping + (
            (z_new - u_new) - (z_old - self._u)) / dt
        self._u = u_new
        self._x = float(x_next)

    # Several pantographs: independent contact points (a point stiffness carries no
    # wave from one to the other), each with the single point's state and update.
    def reset_multi(self, xs, static_forces) -> None:
        """Start every contact point at rest with its static deflection."""
        self._points = []
        for x, f in zip(xs, static_forces):
            self.reset(float(x), float(f))
            self._points.append((self._x, self._u, self._v))

    def wires(self) -> list[tuple[float, float]]:
        """Wire height and velocity at every contact point."""
        if self._points is None:
            return [self.wire()]
        return [(self.unloaded_height(x) + u, v) for x, u, v in self._points]

    def step_multi(self, dt: float, xs, forces) -> None:
        """Advance every contact point by ``dt`` to ``xs[i]`` under ``forces[i]``."""
        if self._points is None or len(self._points) != len(xs):
            raise ValueError('step_multi() needs reset_multi() with as many contact points')
        out = []
        for (x, u, v), xn, f in zip(self._points, xs, forces):
            self._x, self._u, self._v = x, u, v
            self.step(dt, float(xn), float(f))
            out.append((self._x, self._u, self._v))
        self._points = out

    def evaluation_window(self):
        """Track span range [first, last) that statistics are taken over."""
        if self.evaluation_spans is None:
            return None
        a, b = self.evaluation_spans
        if self._table is not None:
            sup = self.geometry().supports
            n = len(sup) - 1

            def at(i):
                return (i // n) * self._table.period + sup[i % n]
            return (at(a), math.inf) if self.repeat else (sup[a], sup[b])
        if self.repeat:  # endless: from the first evaluated span on
            return a * self.span, math.inf
        return a * self.span, b * self.span


SPECTRA = ('flat', 'german_low')
# German high-speed vertical profile, low interference (Zhai, Vehicle-Track Coupled
# Dynamics, 2020, ch. 3): A (m rad), W_c and W_r (rad/m).
_GERMAN_LOW = (4.032e-7, 0.8246, 0.0206)


def _irregularity(min_wavelength: float, max_wavelength: float, spectrum: str = 'flat',
                  rms: float | None = None, components: int = 64, seed: int = 0):
    """Wavenumbers, phases and amplitudes of a seeded band-limited random profile."""
    if not 0 < min_wavelength < max_wavelength:
        raise ValueError('irregularity needs 0 < min_wavelength < max_wavelength')
    rng = np.random.default_rng(seed)
    wavelengths = np.geomspace(min_wavelength, max_wavelength, components)
    k = 2 * np.pi / wavelengths
    phase = rng.uniform(0.0, 2 * np.pi, components)
    if spectrum == 'flat':
        if rms is None:
            raise ValueError('a flat irregularity spectrum needs its rms')
        # Each cosine has variance a^2 / 2, so the sum has rms a sqrt(n / 2).
        amp = np.full(components, rms / math.sqrt(components / 2.0))
    elif spectrum == 'german_low':
        a, wc, wr = _GERMAN_LOW
        psd = a * wc ** 2 / ((k ** 2 + wr ** 2) * (k ** 2 + wc ** 2))
        amp = np.sqrt(2.0 * psd * np.abs(np.gradient(k)))
    else:
        raise ValueError(f'unknown irregularity spectrum {spectrum!r}; known: {SPECTRA}')
    return k, phase, amp


def fit_span_stiffness(x, k, span: float, support: float = 0.0) -> tuple[float, float]:
    """Least-squares k0 and a of k0 (1 + a cos(2 pi s / L)) to stiffness samples.

    ``s`` is measured from the support at ``support``; used to derive the simple line
    from the static elasticity of a finite-element line.
    """
    s = np.asarray(x, dtype=float) - support
    A = np.column_stack([np.ones_like(s), np.cos(2 * np.pi * s / span)])
    (k0, ka), *_ = np.linalg.lstsq(A, np.asarray(k, dtype=float), rcond=None)
    return float(k0), float(ka / k0)
