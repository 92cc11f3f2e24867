model: simple
description: >-
  The simple line as a sequence of two sections, 60 m and 50 m spans, repeated without
  end: a run crosses a section boundary every 600 m.
source: >-
  Section A is config/catenaries/simple.yaml unchanged: the EN 50318 reference line
  (10 spans of 60 m, contact wire 20 kN, 1.35 kg/m) reduced to a point stiffness,
  k0 = 2912.5 N/m, a = 0.383, fitted to FemCatenary.static_stiffness over its centre
  span under 120 N. Section B (assumption of this project, to have sections that
  differ in span length as on curves, where the stagger limits the span): the same
  reference line with 50 m spans and its 9 droppers at the same fractions of the span
  (positions x 50/60: 4.17, 8.75, ... 45.83 m), wires, tensions and supports
  unchanged; its static point stiffness over the centre span (200-250 m of a 10-span
  line, every 1 m, 120 N) is 4767 N/m at the support and 2583 N/m at mid-span, and
  the first harmonic fitted by least squares (fit_span_stiffness) gives
  k0 = 3407.8 N/m, a = 0.353 (test/physics/catenary/test_sections.py recomputes
  both sections). Damping in both: the contact wire's wave impedance
  2 sqrt(T rho) = 2 sqrt(20000 x 1.35) = 328.6 Ns/m (same wire, same tension). The
  dropper marks of section B are those of section A scaled by 50/60. Section lengths
  (10 x 60 m and 12 x 50 m, 600 m each) are a choice of this example, shorter than
  real tension sections (typically over a kilometre) so that short runs cross
  boundaries. At a boundary the point stiffness steps from one section's support
  value k0 (1 + a) to the other's, 4028 N/m (A) and 4611 N/m (B), +14.5 % (the point
  model has no overlap span, so the contact force steps by about 6 N in one tick
  there at 250 km/h; simple.py). Statistics leave out the first span.
parameters:
  line:
    repeat: true
    sections:
      - {name: A 60 m spans}
      - name: B 50 m spans
        span: 50.0
        n_spans: 12
        k0: 3407.8
        variation: 0.353
        droppers: {spacing: 5.4167, offset: 3.3333}
  span: 60.0
  n_spans: 10
  k0: 2912.5
  variation: 0.383
  wire_tension: 20000.0
  wire_mass: 1.35
  presag: 0.0
  droppers:
    spacing: 6.5
    offset: 4.0
    variation: 0.0
  nominal_height: 5.3
  evaluation_spans: [1, 21]
