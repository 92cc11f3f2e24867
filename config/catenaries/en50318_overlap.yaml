model: fem
description: >-
  Two tension sections of the EN 50318:2002 reference catenary (annex A) joined by a
  three-span overlap, repeated without end: a chain of anchored sections in which the
  panhead passes from one contact wire to the other every 840 m.
source: >-
  Each section is config/catenaries/en50318_reference.yaml unchanged (its values and
  their sources are stated there: 60 m spans, contact wire 1.35 kg/m at 20 kN, EI
  195 N m2, messenger 1.07 kg/m at 16 kN, 9 droppers per span at 100 kN/m, steady arm
  300 N/m and 1 kg, messenger support 50 kN/m, system height 1.2 m, Rayleigh alpha
  0.0125 1/s, beta 1e-4 s, contact stiffness 50 kN/m per wire, no presag), anchored at
  both ends, 10 spans each as the reference line (real sections are 1.2-1.5 km; ten
  spans keep the runs short, and are more than the 2 x 3 + 1 spans two overlaps need).
  The sections share the 4 supports of each overlap. Overlap geometry (an assumption of
  this project, stated, not taken from a cited design: typical values for a three-span
  overlap of a high-speed line, the out-of-running wire raised by about 0.1-0.2 m at
  the inner overlap supports and about 0.5 m at the outer one toward its anchor): the
  contact wire of the section leaving service is at 0, 0, 0.15 and 0.5 m above the
  nominal height at the overlap's supports S0-S3, the one entering service at 0.5,
  0.15, 0 and 0 m, linear between supports, so the two wires cross at the middle of
  the centre span (both 0.075 m up there) and the transfer happens there. The
  messenger rises with its contact wire (droppers of the same length as in the open
  spans); each section's wires end at the overlap's outer support (their anchor,
  fixed there; the anchor span beyond it is not modelled). The lateral offset of the
  two wires (about 0.2 m) does not enter this plane model. Statistics from span 4 of
  the track (240 m, past the start-up at rest and the first overlap, 0-180 m) to the
  run's end. Run with `panto simulate --catenary en50318_overlap
  --distance D` or the study config/studies/overlap_300.yaml.
parameters:
  line:
    repeat: true
    sections:
      - {name: A}
      - {name: B}
    overlap:
      spans: 3
      heights:
        outgoing: [0.0, 0.0, 0.15, 0.5]
        incoming: [0.5, 0.15, 0.0, 0.0]
  spans: {number: 10, length: 60.0}
  contact_wire: {mass: 1.35, tension: 20000.0, bending_stiffness: 195.0}
  messenger: {mass: 1.07, tension: 16000.0, bending_stiffness: 131.7}
  droppers:
    positions: [5.0, 10.5, 17.0, 23.5, 30.0, 36.5, 43.0, 49.5, 55.0]
    stiffness: 100000.0
    mass: 0.0
    clamp_mass_contact: 0.0
    clamp_mass_messenger: 0.0
  steady_arm: {stiffness: 300.0, mass: 1.0}
  messenger_support: {stiffness: 50000.0, mass: 0.0}
  system_height: 1.2
  presag: 0.0
  damping: {alpha: 0.0125, beta: 1.0e-4}
  mesh: {element_length: 0.5, band: 20.0}
  evaluation_spans: [4, 14]
  contact_stiffness: 50000.0
  coupling: force
  nominal_height: 5.3
