name: spontaneous
description: Spontaneous quiet breathing, Pmus 7 cmH2O through the lung model; band 1.0-2.9 cm excursion (Boussuges 2009)
breathing:
  period: 4.0
  waveform: physiological
  ie_ratio: 2.0
  bucket: 2.0
  pump: 2.0
  sternal_forward: 1.5
  sternal_up: 1.0
ventilation:
  mode: spontaneous
  muscle_pressure: 7.0
