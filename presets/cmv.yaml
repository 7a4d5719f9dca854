name: cmv
description: Controlled mandatory ventilation, passive, 16/min, I:E 1:2, ribs at most 2 deg
breathing:
  mode: cmv
  period: 3.75
  waveform: physiological
  ie_ratio: 2.0
  breath_force: 30.0
  bucket: 2.0
  pump: 2.0
  cmv_max_rib_angle: 2.0
  sternal_forward: 2.0
  sternal_up: 1.0
