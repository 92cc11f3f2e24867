model: simple
description: >-
  Rigid conductor rail of a straddle-type monorail (002_5d83e21e814b2087.txt): a
  continuous rail on insulator brackets along the PC track beam, pressed sideways by
  the pantograph; "height" here is the displacement along the pressing direction.
source: >-
  002_5d83e21e814b2087.txt gives no rail data (NOTES.md: "Not given: ... contact and
  rail stiffness, support spacing, the excitation spectrum"), so every number below is
  a stated assumption or derived from one, none fitted to a result. Support (bracket)
  spacing L = 5 m, assumed (rigid conductor rails are carried every few metres). Rail
  bending stiffness about the contact direction EI = 3.45e5 N m^2, assumed (aluminium,
  E = 69 GPa, with I = 5e-6 m^4 for a composite conductor-rail profile). Mid-span point
  stiffness of a beam continuous over many equal spans on rigid supports,
  k_mid = 91.5 EI / L^3 = 252.5 kN/m (computed with Euler-Bernoulli beam elements over
  21 spans, load at the middle of the centre span); stiffness at a support, that of the
  insulator bracket, k_sup = 2.0 MN/m, assumed. The simple model's
  k0 (1 + a cos(2 pi s / L)) is stiffest at the supports: k0 = (k_sup + k_mid) / 2 =
  1126000 N/m, a = (k_sup - k_mid) / (k_sup + k_mid) = 0.776. Damping c = 2 zeta
  sqrt(k_mid m) with zeta = 0.02 (structural damping, assumed) and m = 25 kg (half a
  span of a 10 kg/m rail, assumed): 100 Ns/m. No sag (a rigid rail is straight), no
  droppers. nominal_height is only a label here (the rail is at the beam's side).
  Statistics leave out the first and last 6 spans (30 m) for the start-up transient.
parameters:
  line: {repeat: false}
  span: 5.0
  n_spans: 60
  k0: 1126000.0
  variation: 0.776
  damping: 100.0
  presag: 0.0
  nominal_height: 1.0
  evaluation_spans: [6, 54]
