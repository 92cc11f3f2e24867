description: >-
  Two EN 50318 reference pantographs 200 m apart at 300 km/h on the finite-element
  EN 50318 line, its spans repeated without end (moving window): the trailing
  pantograph against the leading one.
source: >-
  Pantographs config/pantographs/en50318_reference.yaml (two masses, 120 N static
  uplift), line config/catenaries/en50318_reference.yaml with line.repeat (the moving
  window of panto_ros/physics/catenary/window.py, absorbing ends), partitioned coupling
  at 1 ms as in the HIL loop. The 200 m spacing is the issue's example (measurements
  of pantograph pairs in service, e.g. at 378 km/h, use spacings of this order; the
  value here is a choice, not a cited installation). Speed 300 km/h, the EN 50318
  upper case. Each pantograph is evaluated over the same track positions, 420-1380 m
  (16 spans), after the start-up at rest; the leading one starts at 200 m, the
  trailing at 0 m, and both run 1500 m. 20 Hz low-pass (EN 50317/50318), EN 50367
  limits. Run with `panto simulate --study en50318_pair_300 [--json]`.
pantograph: en50318_reference
catenary: en50318_reference
set: {catenary.line.repeat: true}
speed: 300
pantographs: 2
spacing: 200
distance: 1500
filter: 20
window: [420, 1380]
profile: en50367
