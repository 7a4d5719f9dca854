name: deep_breathing
description: Physiological deep breathing, 6/min, ribs at thesis Table 1; band 4.7-8.5 cm excursion (Boussuges 2009)
breathing:
  mode: physiological
  period: 10.0
  waveform: physiological
  ie_ratio: 1.5
  breath_force: 120.0
  bucket: 6.0
  pump: 6.3
  sternal_forward: 6.0
  sternal_up: 4.0
solver:
  # a 6 cm descent stretches the short anterior muscle next to the sternum to a strain
  # of 3.9 on the default mesh and 2.2 on the BodyParts3D 6k one: the passive wall is
  # pulled down while rib 7 lifts the rim (README, "Known limits"). The default limit,
  # 4, is 3% above that: raise it so only a real blow-up stops the run
  max_strain: 6.0
