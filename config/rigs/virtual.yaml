# The virtual rig of issue 9 (virtual_rig node, panto rig fidelity) and a template for a
# real rig's file: replace the actuator values by `panto rig identify` results, the
# segment mass and load-cell values by the rig's data sheets, the limits by the rig's
# safety assessment. Units: SI (m, s, N, kg, Hz).
description: Virtual HIL rig - wire-segment actuator, 2 kg segment, load cell, envelope.
source: >-
  Actuator delay 5 ms, natural frequency 40 Hz, damping 0.7, segment mass 2 kg and
  load-cell noise 0.5 N rms: the fidelity case of issue 9. Every other value is a
  stated assumption of this project, chosen before any fidelity result was seen
  unless said otherwise. Stroke: the EN 50318 validations report an uplift of
  52-60 mm at 250-300 km/h (see config/catenaries/en50318_reference.yaml), so the
  segment needs about +/-0.1 m; the actuator's end stops at -0.2 / +0.25 m and the
  envelope at -0.15 / +0.2 m leave room for the park position 0.15 m above the
  nominal wire height. Velocity limit 1 m/s (actuator) and 0.8 m/s (envelope): the
  wire's vertical speed stays below about 0.3 m/s at 250 km/h (uplift over half a
  span). Acceleration limit 300 m/s^2: above the wire's own (modes to 50 Hz,
  millimetres: a few tens of m/s^2) and below what a 40 Hz actuator does on a
  centimetre step. Load-cell offset 12 N (any value: the tare removes it; non-zero so
  the tare is exercised) and a first-order amplifier low-pass at 500 Hz. Force limit
  350 N for 50 ms: EN 50367 caps the maximum contact force at 350 N for AC lines up
  to 320 km/h; 50 ms lets a single spike through. Loss of contact: below 1 N (twice
  the noise rms, so noise alone never reads as contact) for more than 100 ms. Stale
  samples: 20 ms (20 samples at 1 kHz). Compensation: the 'model' predictor (a Smith
  predictor: the pantograph model that panto run gives the bridge, the pantograph the
  virtual rig simulates, predicts the force over the delay; no tuned value), its panhead put each sample
  where the measured force says the real one is (head_from_force, issue 22: with
  the open-loop model a panhead 10 % heavier than the model makes the loop
  oscillate on the simple line; with it, every head mass from 0.7 to 1.3 times the
  config's holds, see docs/rig.md). The
  'line' predictor's force_trend 0.5 stays for comparison (chosen from a trial of 0,
  0.5 and 1 at 5 ms on the modal window; 0 leaves s 49 % high, 1 makes the loop
  unstable; it also lets the segment chatter above 20 Hz and trip the velocity limit:
  see the README's fidelity table), roll-off of the inverse at 200 Hz (five times the
  actuator's natural frequency). Ramps: park 0.15 m (above the panhead stop at
  0.10 m, so parked means out of contact), approach and park at 0.05 m/s (well inside
  the velocity limit), a trip holds 0.2 s before it parks, the tare averages 500
  samples (0.5 s) and the loop closes once the contact force has stayed within a
  5 N band (4 % of the static force) for 0.5 s at contact; then the train speed
  ramps from 0 to the run speed over 50 m (under a span, so the evaluated spans of
  the shipped lines are run at full speed). Supervision (issue 21, stated
  assumptions): the segment must stay within 5 mm of the actuator model's response
  to the commands (a 1 ms delay error at the wire's 0.3 m/s is 0.3 mm; a stuck
  actuator under a moving command leaves it within a few tens of ms) for no longer
  than 50 ms; parked means measured within 2 mm of park (moving under 20 mm/s)
  within 2 s of the command reaching it (ten times the 40 Hz actuator's settling);
  a load-cell drift at park beyond 2 % of the t0 force (about 2.4 N here, five
  noise rms) degrades the run; a bridge that ran nothing for 200 ms (ten stale
  limits) trips, since the rig held a stale command all that time.
actuator:
  delay: 0.005              # s
  natural_frequency: 40.0   # Hz
  damping: 0.7
  stroke: [-0.2, 0.25]      # m, end stops of the segment height
  velocity_limit: 1.0       # m/s
segment:
  mass: 2.0                 # kg between the load cell and the contact
load_cell:
  offset: 12.0              # N
  noise_rms: 0.5            # N
  cutoff: 500.0             # Hz, first-order
compensation:
  predictor: model          # none | taylor | line | model
  rolloff: 200.0            # Hz
  horizon_extra: 0.0        # s
  force_trend: 0.5
  head_from_force: true     # the model's panhead where the measured force puts it (issue 22)
ramps:
  park: 0.15                # m
  approach_velocity: 0.05   # m/s
  hold_time: 0.2            # s
  park_velocity: 0.05       # m/s
  tare_samples: 500
  settle_time: 0.5          # s
  settle_band: 5.0          # N, peak to peak
  speed_ramp: 50.0          # m, the train speed ramps from 0 to the run speed
virtual:
  pantograph_stop: 0.10     # m, the virtual rig's upper stop of the panhead
limits:
  stroke: [-0.15, 0.2]      # m
  velocity: 0.8             # m/s
  acceleration: 300.0       # m/s^2
  force_max: 350.0          # N
  force_time: 0.05          # s
  contact_min: 1.0          # N
  contact_loss_time: 0.1    # s
  stale: 0.02               # s
  follow_error: 0.005       # m, measured segment off the actuator model's response ...
  follow_time: 0.05         # s, ... this long: not_following
  park_tolerance: 0.002     # m, parked when measured this close to park ...
  park_timeout: 2.0         # s, ... within this after the command reached it
  offset_drift: 0.02        # 1, load-cell drift at park beyond this share of the t0 force
  bridge_stall: 0.1         # s, the bridge running nothing this long trips (its catch-up
                            # after 150-180 ms in the loop pressed 219-318 N: docs/rig.md)
  chatter_count: 3          # contact losses (each ended by a landing) ... (2 trips faithful
                            # runs: docs/rig.md, "Why three contact losses")
  chatter_window: 0.25      # s, ... within this: contact_chatter (the loop oscillates)
