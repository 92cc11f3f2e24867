model: fem
description: EN 50318:2002 reference catenary (annex A), plane finite-element model.
source: >-
  EN 50318:2002 "Railway applications - Current collection systems - Validation of
  simulation of the dynamic interaction between pantograph and overhead contact line",
  annex A reference model, with the values as reported in public sources (the
  standard's own text was not available to check them): 10 spans of 60 m; contact
  wire 1.35 kg/m, 20 kN, EI 195 N m2; messenger wire 1.07 kg/m, 16 kN, EI 131.7 N m2;
  9 droppers per span at 5, 10.5, 17, 23.5, 30, 36.5, 43, 49.5 and 55 m, 100 kN/m in
  tension and none in compression; steady arm 300 N/m; messenger support 50 kN/m;
  system height 1.2 m; contact stiffness 50 kN/m (contact.py). Published FE
  validations reproducing these ranges: e.g. the PAC model validation table (Fm
  118.2 / 118.7 N, s 27.6 / 32.8 N, uplift 52.2 / 59.7 mm at 250 / 300 km/h).
  Inputs the public descriptions leave open, chosen before any result was seen
  (docs/en50318.md gives the reasons): no presag (contact wire level at the droppers
  and supports, as the reference model is usually described); steady arm mass 1 kg
  lumped at the contact wire (the value the independent rebuild in
  shared/seeds/NOTES.md used); no dropper or clamp mass (none given); Rayleigh damping
  alpha = 0.0125 1/s, beta = 1e-4 s, the coefficients of the 2015 pantograph-catenary
  benchmark catenary (Bruni et al., Vehicle System Dynamics 53(3), 2015), about
  0.3-0.6 % of critical over 10-20 Hz; both wires anchored at the line ends.
  Statistics over spans 5 and 6 (240-360 m), the two central spans. line.repeat: the
  spans repeated without end; window (used when the line repeats or window.moving is
  set): 2 spans behind the rearmost pantograph, 3 ahead of the leading one, and at
  each open end a damping layer of 4 spans on the line's mesh and 6 tail spans meshed
  at 2.2 m, a choice of this project measured against a fixed line long enough that
  no wave comes back (docs/en50318.md, section 10).
parameters:
  line: {repeat: false}
  window: {moving: false, behind: 2, ahead: 3, absorber_spans: 4, tail_spans: 6, tail_element: 2.2}
  spans: {number: 10, length: 60.0}
  contact_wire: {mass: 1.35, tension: 20000.0, bending_stiffness: 195.0}
  messenger: {mass: 1.07, tension: 16000.0, bending_stiffness: 131.7}
  droppers:
    positions: [5.0, 10.5, 17.0, 23.5, 30.0, 36.5, 43.0, 49.5, 55.0]
    stiffness: 100000.0
    mass: 0.0
    clamp_mass_contact: 0.0
    clamp_mass_messenger: 0.0
  steady_arm: {stiffness: 300.0, mass: 1.0}
  messenger_support: {stiffness: 50000.0, mass: 0.0}
  system_height: 1.2
  presag: 0.0
  damping: {alpha: 0.0125, beta: 1.0e-4}
  mesh: {element_length: 0.5, band: 20.0}
  evaluation_spans: [4, 6]
  contact_stiffness: 50000.0
  coupling: force
  nominal_height: 5.3
