model: simple
description: Fast span-periodic line for the end-to-end loop and parameter studies.
source: >-
  The EN 50318 reference line (config/catenaries/en50318_reference.yaml) reduced to a
  point stiffness. Span and number of spans as that line (10 x 60 m). Stiffness: the
  static point stiffness of the finite-element reference line along its centre span
  (240-300 m) under the 120 N static force, computed with FemCatenary.static_stiffness
  every 1 m (4054 N/m at the support, 2162 N/m at mid-span), and the first harmonic
  k0 (1 + a cos(2 pi s / L)) fitted to it by least squares (fit_span_stiffness):
  k0 = 2912.5 N/m, a = 0.383 (test/physics/test_simple_catenary.py recomputes them).
  Damping: the contact wire's wave impedance seen from the contact point,
  2 sqrt(T rho) = 2 sqrt(20000 x 1.35) = 328.6 Ns/m, computed from wire_tension and
  wire_mass. No presag (the reference line's contact wire is level). Statistics leave
  out the first and last span.
parameters:
  line: {repeat: false}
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
  evaluation_spans: [1, 9]
