description: >-
  Monte Carlo study of the geometry deviation: the EN 50318 reference pantograph at
  300 km/h on the FE EN 50318 line lengthened to 20 spans, as built with 50 seeds of
  config/deviations/psd_5mm.yaml, against the same line as designed (the ideal line,
  run alongside).
source: >-
  Pantograph config/pantographs/en50318_reference.yaml; line
  config/catenaries/en50318_reference.yaml with 20 spans instead of 10 so that the
  statistics cover 12 spans (720 m, spans 4-16) rather than the standard's 2, and the
  dispersion reflects the deviation rather than which two spans were evaluated (a
  choice of this project; the ideal line's figures over these 12 spans are the
  reference). Deviation: config/deviations/psd_5mm.yaml (its source: form after Song,
  Jiang, Navik and Ronnquist 2021, every value an assumption). Seeds 0-49 (50 runs),
  partitioned coupling at 1 ms, 20 Hz low-pass (EN 50317/50318), EN 50367 limits.
  Song et al. suggest resolving 1/16 of the dropper interval in the force (about
  0.4 m, 200 Hz at 300 km/h); this FE line is meshed for a 20 Hz band (0.5 m
  elements) and its deviation acts at the held points only, so the study keeps the
  standard's 20 Hz. Run with `panto sweep deviation_mc_300`.
pantograph: en50318_reference
catenary: en50318_reference
set: {catenary.spans.number: 20, catenary.evaluation_spans: [4, 16]}
speed: 300
parameter: seed
range: [0, 49, 50]
deviation: psd_5mm
filter: 20
window: default
profile: en50367
