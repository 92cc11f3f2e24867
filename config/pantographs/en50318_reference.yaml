model: lumped
description: EN 50318 reference pantograph (two masses), for the standard's validation case.
source: >-
  EN 50318:2002 reference pantograph model as used by public reimplementations and
  validations (e.g. Bruni et al., "The results of the pantograph-catenary interaction
  benchmark", Vehicle System Dynamics 53(3), 2015, which recalls the EN 50318 model):
  head (upper) mass 7.2 kg, frame (lower) mass 15 kg, head spring 4200 N/m, frame
  spring 50 N/m, head damper 10 Ns/m, frame damper 90 Ns/m. Static uplift 120 N on the
  frame: published validations report a mean force near 118 N, consistent with the
  standard's 120 N. The standard's own text was not available to check these values.
  Stroke ends (a stated assumption of this project, no source gives them): stiff
  damped stops on the frame 1.0 m below and 1.0 m above the working height
  (pantographs work over a range of about 2 m), 1 MN/m and 4 kN s/m (a third to
  a half of critical on the frame), so a sustained command cannot drive the model
  metres away; nothing in the validated runs comes near them.
parameters:
  masses: [15.0, 7.2]
  stiffness: [50.0, 4200.0]
  damping: [90.0, 10.0]
  static_force: 120.0
  body_names: [frame, head]
  stroke_end: {lower: -1.0, upper: 1.0, stiffness: 1000000.0, damping: 4000.0}
