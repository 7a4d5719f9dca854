name: pressure_control
description: Pressure control 12 over PEEP 5, stiff lung C 0.04 L/cmH2O, 18/min, passive; band VT 4-8 mL/kg, Pplat <= 30 (ARDSNet)
breathing:
  mode: cmv
  period: 3.33
  waveform: physiological
  ie_ratio: 2.0
  bucket: 2.0
  pump: 2.0
ventilation:
  mode: pressure_control
  compliance: 0.04
  resistance: 8.0
  peep: 5.0
  inspiratory_pressure: 12.0
