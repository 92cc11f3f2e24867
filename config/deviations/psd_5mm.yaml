description: >-
  A contact wire as built: a random vertical deviation of a stated PSD (5 mm r.m.s.
  over wavelengths of 13-300 m), dropper-length errors of 2 mm and dropper-position
  errors of 50 mm (standard deviations), drawn from a seed.
source: >-
  The form of the model follows Song, Jiang, Navik and Ronnquist (2021), "Geometry
  deviation effects of railway catenaries on pantograph-catenary interaction: a case
  study in Norwegian Railway System", Railway Engineering Science 29(4) 350-361
  (https://doi.org/10.1007/s40534-021-00251-0): the vertical deviation of the contact
  wire as a PSD, the longitudinal one (dropper positions) as a Gaussian. Their fitted
  PSD and measured dispersions were not available to this project (only the abstract
  and introduction could be read), so every number here is an ASSUMPTION of this
  project, chosen before any result was seen: a one-sided PSD S(f) = C f^-2 (f in
  cycles/m), the roll-off of the mid band of the German track-irregularity spectra
  (Zhai, Vehicle-Track Coupled Dynamics, 2020, ch. 3, which fall as W^-2 between
  W_r and W_c), not a measured catenary spectrum; C set so that the r.m.s. over the
  band is 5 mm (10 mm with 3 mm dropper-length errors left 7 of 50 seeds of the
  20-span EN 50318 line with a dropper slack or in compression at rest, which the FE
  line does not build; 5 mm and 2 mm left none; chosen on that feasibility, before any
  dynamic result was seen); band
  13-300 m: 13 m is twice the longest dropper interval of the EN 50318 reference line
  (6.5 m), the shortest wavelength its held points (droppers and steady arms) resolve,
  and 300 m (5 spans; below 0.3 Hz at 300 km/h) the longest that is not followed
  quasi-statically. Dropper-length error 2 mm and dropper-position error 50 mm
  (Gaussian, standard deviations, independent per dropper) are assumed manufacturing
  and installation tolerances. 2048 cosines (spectral representation): the profile
  repeats every 2 / df = 2 x 2048 / (1/13 - 1/300) m, about 55 km.
vertical:
  psd:
    form: power_law
    rms: 0.005
    exponent: 2.0
    wavelengths: [13.0, 300.0]
    components: 2048
droppers:
  length_error: 0.002
  position_error: 0.05
