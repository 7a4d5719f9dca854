name: deep_spontaneous
description: Deep spontaneous breath through the lung model, Pmus 24 cmH2O, 6/min; band 4.7-8.5 cm excursion (Boussuges 2009)
breathing:
  period: 10.0
  waveform: physiological
  ie_ratio: 1.5
  # the chest wall of `spontaneous`: with the lung model the ribs and the sternum follow
  # the lung volume, these angles and shifts at 0.5 L and up to 3 times them from 1.5 L,
  # so at this breath's 2.35 L rib 9 turns 6 / 6 degrees (thesis Table 1's maximum) and
  # rib 7 7.9 / 6.3 (Wilson 1987, FRC to TLC: about 10 / 7)
  bucket: 2.0
  pump: 2.0
  sternal_forward: 1.5
  sternal_up: 1.0
ventilation:
  mode: spontaneous
  muscle_pressure: 24.0
