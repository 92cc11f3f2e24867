model: lagrange
name: 160EC, two generalised coordinates (Lagrange / Kane)
description: >-
  The 160EC single-arm pantograph in the lower-arm angle and the head-suspension
  extension, eq. (4) of 003_81661b13220cdf9d.txt, with the equivalent masses and
  stiffnesses of the same pantograph from 004_bfcaabf2d6163f0d.txt.
source: >-
  Equations: 003_81661b13220cdf9d.txt eqs. (2)-(4) (Lagrange) and (10) (Kane), read as in
  seeds/NOTES.md (K7 a compliance, the head's weight in Qy). 003 prints no masses, lengths
  or inertias. Masses and stiffnesses: 004_bfcaabf2d6163f0d.txt Sec. 2, eq. (7):
  ma = 37.12 kg (frame equivalent mass at the head), ms = 19.87 kg (= M6, head),
  ka = 50 N/m (frame), ks = 16000 N/m (suspension, K7 = 1/ks).
  Drive torque on the lower arm: 003 Sec. 4.3 / Fig. 8, 1200 N m at 0 rad to 250 N m at
  1.6 rad, a prescribed input; only the end points are printed, so it is linear between
  them (ASSUMPTION). ASSUMPTIONS (no source gives them): equal-arm mirror linkage with the
  frame top on the vertical through the base pivot, h = 2 L sin(alpha); uniform slender
  arms, upper arm half the frame mass; arm masses set so the frame's equivalent mass at
  the working angle equals ma; working angle where T/h' is stationary (0.620 rad); the
  frame spring ka acts at the frame top, free at the working angle; static contact force
  F0 = 110 N, the nominal value for 3 kV d.c. pantographs as recalled from EN 50367 (not
  in the project's sources, so an assumption); the arm length follows from F0 (0.647 m).
  Damping: neither paper gives any; 5 % of critical assumed for each of 004's two
  springs with its own mass: head 2*0.05*sqrt(ks*ms) = 56.4 N s/m, frame
  2*0.05*sqrt(ka*ma) = 4.31 N s/m (referred to the frame-top height). g = 9.81 m/s^2.
  Stroke ends (a stated assumption of this project, no source gives them): stiff damped
  one-sided stops on the lower-arm angle at 0.05 rad (the frame housed, frame top
  0.065 m above the pivot, head 0.68 m below the working position) and 1.30 rad (below
  the toggle at pi/2, where h' = 0; frame top 1.248 m, head 0.50 m above the working
  position), 1e6 N m/rad and 5000 N m s/rad (0.34 of critical on the arm's inertia at
  the lower stop, 0.61 at the upper), so a sustained command (or the drive with no wire
  to push on) cannot turn the arm through the roof or over the toggle; the validated
  runs keep alpha within 0.30-0.90 rad.
parameters:
  frame_equivalent_mass: 37.12   # kg, 004 ma
  head_mass: 19.87               # kg, 004 ms (M6 of 003)
  frame_stiffness: 50.0          # N/m, 004 ka
  head_stiffness: 16000.0        # N/m, 004 ks (K7 = 1/ks)
  frame_damping: 4.31            # N s/m, assumed 5 % (see source)
  head_damping: 56.4             # N s/m, assumed 5 % (see source)
  static_force: 110.0            # N, assumed (see source)
  upper_arm_mass_fraction: 0.5   # assumed
  drive_angles: [0.0, 1.6]       # rad, 003 Fig. 8 end points
  drive_torques: [1200.0, 250.0]  # N m, 003 Fig. 8 end points
  gravity: 9.81
  form: lagrange                 # or kane: same trajectories to 1e-6
  stroke_end: {lower: 0.05, upper: 1.30, stiffness: 1000000.0, damping: 5000.0}  # rad, assumed
