name: assisted
description: Assisted ventilation, the patient does half the work, 16/min, I:E 1:2
breathing:
  mode: assisted
  patient_fraction: 0.5
  period: 3.75
  waveform: physiological
  ie_ratio: 2.0
  breath_force: 30.0
  bucket: 4.0
  pump: 4.0
  cmv_max_rib_angle: 2.0
  sternal_forward: 2.0
  sternal_up: 1.0
