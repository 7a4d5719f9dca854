name: spontaneous
description: Spontaneous quiet breathing from a muscle pressure through the lung model (VT about 500 mL)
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
