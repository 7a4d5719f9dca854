name: pressure_support
description: Pressure support 5 over PEEP 5 (C 0.06 L/cmH2O), flow-cycled at 25% of peak, weak effort; band VT 4-8 mL/kg (ARDSNet 2000)
breathing:
  mode: assisted
  period: 3.75
  waveform: physiological
  ie_ratio: 2.0
  bucket: 2.0
  pump: 2.0
ventilation:
  mode: pressure_support
  peep: 5.0
  support_pressure: 5.0
  compliance: 0.06
  muscle_pressure: 3.0
  resistance: 6.0
