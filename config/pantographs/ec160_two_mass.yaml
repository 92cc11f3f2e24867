model: lumped
description: 160EC current collector, equivalent two-mass model (arms + slipper).
source: >-
  004_bfcaabf2d6163f0d.txt (Modal analysis of railway current collectors using Autodesk
  Inventor), section 2, eq. (1) and the "typical values" before eq. (7): ma = 37.12 kg,
  ms = 19.87 kg, ka = 50 N/m, ks = 16000 N/m. The paper's modal analysis is undamped and
  gives no damping or lift force: damping is zero here, and the static force is the
  EN 50367 mean-force minimum at 0 km/h (60 N), an assumption that does not affect the
  modes.
  Stroke ends (a stated assumption of this project, no source gives them): stiff
  damped stops on the frame 1.0 m below and 1.0 m above the working height
  (pantographs work over a range of about 2 m), 1 MN/m and 4 kN s/m (a third to
  a half of critical on the frame), so a sustained command cannot drive the model
  metres away; nothing in the validated runs comes near them.
parameters:
  masses: [37.12, 19.87]
  stiffness: [50.0, 16000.0]
  damping: [0.0, 0.0]
  static_force: 60.0
  body_names: [arms, slipper]
  stroke_end: {lower: -1.0, upper: 1.0, stiffness: 1000000.0, damping: 4000.0}
