model: modal
name: High-speed pantograph, modal superposition under aerodynamic load
description: >-
  The flexible high-speed pantograph of 001_71813f155f1cad3b.txt as a modal state space
  (Table 7 frequencies), with component uplift from its Tables 2-5 and a tunnel-entry
  load history; the pantograph alone (the paper's wire spring is taken out of the modes).
source: >-
  001_71813f155f1cad3b.txt (Wang et al., Appl. Sci. 2024, 14, 4493): modal equations
  Sec. 4 eqs. (7)-(18); frequencies Table 7 "with preload" (computed with the contact
  wire as a spring at the strip midpoint and the airbag as 3300 N/m, Sec. 3.2); static
  force F0 = 70 N (Sec. 3.2); wire spring k_c = 4500 N/m, which the paper does not print
  but its own numbers fix ((Fmax - 70) / max displacement = 4496-4510 N/m in all eight
  cases, seeds/NOTES.md); component uplift Tables 2-5 (config/data/hs_modal, copied from
  seeds/tables/001 with EXTRACTION.md's readings); tunnel entry about 2 s into the run,
  tunnel 255 m, lead car 25.8 m, surface pressure +4000/-3200 Pa open air and
  +8000/-4500 Pa in the tunnel (Secs. 2.2-2.3, 5.1).
  ASSUMPTIONS (the paper gives none of these): all ten modes are kept (N is not stated);
  only mode 1, "vertical oscillation of the bow head and upper arm" (Sec. 3.2), moves the
  strip midpoint vertically; modes 2-5 are lateral, fore-aft or torsional (Sec. 3.2),
  with no vertical motion at the midpoint of a symmetric strip; modes 6-10 are not
  described, so they get no participation either. Head shape 1 for mode 1. Modal mass
  of mode 1 (head shape 1): mode 1 is the hinged frame turning on its two springs, the
  wire spring at the head and the airbag (3300 N/m between lower arm and base, Sec. 3.2);
  the paper gives no lever for the airbag, so it is ASSUMED to act 1:1 on the head's
  vertical motion (the spring as stated; Sec. 5.2 / Fig. 31 say the airbag stiffness
  visibly changes the contact force, which needs an airbag stiffness at the head of the
  order of k_c, not the few N/m a short lever would leave). Stiffness at the head
  4500 + 3300 = 7800 N/m, so m1 = 7800 / (2 pi 2.29)^2 = 37.68 kg. The other modal masses
  do not act (no participation) and carry the same value. Damping ratio 0.05 in every mode. Mode-1
  shape at the loaded components: the frame turning rigidly about its base pivot, a
  point's vertical motion proportional to its height (the equal-arm linkage of
  ec160_lagrange): head and head bracket 1, upper arm and stabilizer (at mid-height of
  the upper frame) 0.75, lower arm and link arm 0.25; the base frame and insulators do
  not move, so the part of Table 2's "Whole" that no listed component carries does not
  act. The same rigid-frame motion moves the arms fore and aft: a point at mid-length of
  an arm moves by -tan(alpha)/4 per unit of head rise (x along travel, the knee leading,
  i.e. knuckle-upstream; mirrored, +tan(alpha)/4, knuckle-downstream), so the arms'
  resistance (Tables 2-3) does work in mode 1; alpha ASSUMED 0.620 rad (the
  ec160_lagrange working angle; 001 gives no geometry), so -0.1784 for the upper arm,
  stabilizer, lower arm and link arm; the head and its bracket move vertically (none).
  Lateral forces do no work in mode 1. Loads: see panto_ros/physics/pantograph/aero.py (tables as in-tunnel values, open
  air 1/1.736 of them, half-cosine rise over 25.8 m of travel).
  Stroke ends (a stated assumption of this project, the paper gives no stroke): stiff
  damped one-sided stops on the head displacement (phi_h . q, the frame turning in
  mode 1) 1.0 m below and 1.0 m above the working position (pantographs work over a
  range of about 2 m, as for the lumped configs), 1 MN/m and 4 kN s/m (a third of
  critical on the 37.68 kg modal mass), so a sustained command cannot drive the model
  metres away (the airbag's 3300 N/m alone holds the default 1000 N command limit at
  0.36 m; the stops act above about 3 kN); the validated runs keep the head within
  0.11 m of the working position.
parameters:
  frequencies_hz: [2.29, 5.10, 8.79, 10.48, 13.41, 17.22, 23.13, 25.51, 29.31, 34.84]
  damping_ratios: [0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05]
  modal_masses: [37.68, 37.68, 37.68, 37.68, 37.68, 37.68, 37.68, 37.68, 37.68, 37.68]
  head_shape: [1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  component_shapes:
    head: [1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    head_bracket: [1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    upper_arm: [0.75, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    stabilizer: [0.75, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    link_arm: [0.25, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    lower_arm: [0.25, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  drag_shapes:                         # fore-aft, knuckle-upstream; mirrored downstream
    upper_arm: [-0.1784, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    stabilizer: [-0.1784, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    link_arm: [-0.1784, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    lower_arm: [-0.1784, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  embedded_contact_stiffness: 4500.0   # N/m, taken out of the modes (NOTES.md)
  static_force: 70.0                   # N, Sec. 3.2
  stroke_end: {lower: -1.0, upper: 1.0, stiffness: 1000000.0, damping: 4000.0}  # assumed
  aero:
    tables: data/hs_modal              # relative to the config folder
    speed_kmh: 400.0
    direction: knuckle-upstream        # or knuckle-downstream
    tunnel_entry_s: 2.0                # s; negative: open air throughout
    tunnel_length_m: 255.0
    rise_length_m: 25.8
    tunnel_factor: 1.736               # (8000 + 4500) / (4000 + 3200)
