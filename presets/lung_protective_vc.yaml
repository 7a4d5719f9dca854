name: lung_protective_vc
description: Volume control 6 mL/kg PBW, PEEP 5, 16/min, I:E 1:2, passive; band VT 5.5-6.5 mL/kg, Pplat <= 30 (ARDSNet 2000)
breathing:
  mode: cmv
  period: 3.75
  waveform: physiological
  ie_ratio: 2.0
  bucket: 2.0
  pump: 2.0
  sternal_forward: 2.0
  sternal_up: 1.0
ventilation:
  mode: volume_control
  tidal_volume_ml_per_kg: 6.0
  height: 175.0
  sex: male
  peep: 5.0
  flow_waveform: square
