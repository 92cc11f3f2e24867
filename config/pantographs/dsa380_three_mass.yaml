model: lumped
description: DSA380 high-speed pantograph, three-mass model.
source: >-
  Three-mass DSA380 parameters as published in the pantograph-catenary literature
  (values given in the project's issue, from the literature): masses (head, upper frame,
  lower frame) 7.12 / 6.0 / 5.8 kg, stiffness 9430 / 14100 / 0.1 N/m, damping
  0 / 0 / 70 Ns/m, static force 70 N. Listed here bottom-up (lower frame first), each
  element joining a mass to the one below it.
  Stroke ends (a stated assumption of this project, no source gives them): stiff
  damped stops on the frame 1.0 m below and 1.0 m above the working height
  (pantographs work over a range of about 2 m), 1 MN/m and 4 kN s/m (0.83 of
  critical on the 5.8 kg lower frame), so a sustained command cannot drive the model
  metres away; nothing in the validated runs comes near them.
parameters:
  masses: [5.8, 6.0, 7.12]
  stiffness: [0.1, 14100.0, 9430.0]
  damping: [70.0, 0.0, 0.0]
  static_force: 70.0
  body_names: [lower_frame, upper_frame, head]
  stroke_end: {lower: -1.0, upper: 1.0, stiffness: 1000000.0, damping: 4000.0}
