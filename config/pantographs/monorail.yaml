model: lumped
description: Straddle-type monorail pantograph, panhead on a one-DOF frame.
source: >-
  002_5d83e21e814b2087.txt, section 3.2: the panhead follows Newton's law (eq. 3) with
  the head elastic element of eq. (4) between the head and the frame point G; the frame
  has one degree of freedom (alpha, eq. 5). The paper gives no baseline values, no frame
  parameters and no static force. Assumptions, stated here and never tuned to a result:
  head mass 3 kg, head stiffness 10 N/mm and head damping 100 Ns/m, the middle of the
  ranges the paper studies (1-7 kg, 5-20 N/mm, 0-200 Ns/m); the frame reduced to an
  equivalent vertical mass of 10 kg on a 100 N/m characteristic with 50 Ns/m (a light
  frame, as in the two-mass models of 004 and EN 50318); static force 59 N, the paper's
  optimum mean contact force (section 2.4). The head spring's free length (delta l0) is
  folded into the reference configuration.
  Stroke ends (a stated assumption of this project, the paper gives no stroke): stiff
  damped stops on the frame 1.0 m below and 1.0 m above the working height (the range
  the project assumes for every lumped pantograph), 1 MN/m and 3 kN s/m (about half of
  critical on the 10 kg frame), so a sustained command cannot drive the model metres
  away (the 100 N/m frame would put 1000 N at 10 m); the validated runs keep the
  frame within 0.02 m of the working height.
parameters:
  masses: [10.0, 3.0]
  stiffness: [100.0, 10000.0]
  damping: [50.0, 100.0]
  static_force: 59.0
  body_names: [frame, head]
  stroke_end: {lower: -1.0, upper: 1.0, stiffness: 1000000.0, damping: 3000.0}
