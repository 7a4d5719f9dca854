name: quiet_breathing
description: Physiological quiet breathing, 15/min, I:E 1:2; band 1.0-2.9 cm excursion (Boussuges 2009)
breathing:
  mode: physiological
  period: 4.0
  waveform: physiological
  ie_ratio: 2.0
  breath_force: 30.0
  bucket: 2.0
  pump: 2.0
  sternal_forward: 1.5
  sternal_up: 1.0
