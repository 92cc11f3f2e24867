description: >-
  The EN 50318 reference pantograph at 250 and 300 km/h over two tension sections of
  the EN 50318 reference line and the three-span overlaps between them: the indices in
  the overlaps against the open spans.
source: >-
  Pantograph config/pantographs/en50318_reference.yaml (two masses, 120 N static
  uplift); line config/catenaries/en50318_overlap.yaml (two 10-span sections of the
  EN 50318 reference line, 3-span overlaps of stated geometry, repeated: an overlap
  every 420 m), partitioned coupling at 1 ms with one penalty force per contact wire
  (physics/catenary/overlap.py). 250 and 300 km/h are EN 50318's two reference speeds.
  Run 1740 m from 0; evaluated over 240-1680 m (24 spans: the overlaps at 420-600,
  840-1020 and 1260-1440 m, 9 of the spans, and 15 open spans), after the start-up at
  rest and the first overlap. 20 Hz low-pass (EN 50317/50318), EN 50367 limits. Run with
  `panto sweep overlap_300` (table and CSV with overlap_* and open_* columns); the
  force plot with the overlaps shaded: `panto simulate --pantograph en50318_reference
  --catenary en50318_overlap --speed 300 --distance 1740 --window 240 1680 --filter
  --plot overlap_300.png`. docs/overlap.md gives the results.
pantograph: en50318_reference
catenary: en50318_overlap
parameter: speed
values: [250, 300]
distance: 1740
filter: 20
window: [240, 1680]
profile: en50367
