name: deep_spontaneous
description: Deep spontaneous breath through the lung model, Pmus 24 cmH2O, 6/min; band 4.7-8.5 cm excursion (Boussuges 2009)
breathing:
  period: 10.0
  waveform: physiological
  ie_ratio: 1.5
  bucket: 6.0
  pump: 6.3
  sternal_forward: 6.0
  sternal_up: 4.0
solver:
  # a 5 cm descent stretches the short anterior muscle next to the sternum to a strain
  # of 7.0 on the default mesh and 8.7 on the BodyParts3D 6k one (the thesis's buckling
  # artefact, section 10.1; less without the through-thickness element, which keeps the
  # sheets from slipping through each other)
  max_strain: 10.0
ventilation:
  mode: spontaneous
  muscle_pressure: 24.0
