"""A single-compartment lung: ventilator settings and patient effort into pressures.

Equation of motion of the respiratory system (one resistance R, one compliance C; volume
V above the end-expiratory volume at PEEP, flow Q = dV/dt)::

    P_vent(t) + P_mus(t) = V / C + R Q            (P_vent = airway pressure - PEEP)

- spontaneous and CPAP: P_vent = 0 (CPAP only adds PEEP);
- pressure control: P_vent = inspiratory pressure during the inspiratory time, else 0;
- pressure support: triggered by the patient, cycled by flow (below);
- volume control: the flow is imposed during the inspiratory time (square, rising ramp
  or decelerating ramp, delivering V_T = tidal mL/kg x predicted body weight), then
  passive exhalation, Q = (P_mus - V / C) / R.

P_mus(t) = muscle_pressure x drive(phase) (the breathing waveform).

Pressure support, breath by breath, as a ventilator gives it:

1. Before the trigger the ventilator only holds PEEP (P_vent = 0), and the patient's own
   effort moves the gas::

       Q = (P_mus - V / C) / R

   V / C is what is left of the last breath's recoil (the lung not yet back at its
   end-expiratory volume, an intrinsic PEEP) that the effort must overcome first.
2. Flow trigger: the support comes on at the first step of the patient's inspiratory
   phase (phase < Ti / T) at which that flow reaches Q_trigger = ``trigger_flow``
   (given in L/min; / 60 in L/s), i.e. when P_mus >= V / C + R Q_trigger. The trigger delay is not set: it is
   the time the P_mus ramp takes to get there, longer for a weak effort, a high R or a
   lung not yet emptied.
3. Support: P_vent = ``support_pressure``, Q = (P_vent + P_mus - V / C) / R, until the
   inspiratory flow falls below ``cycle_off_fraction`` of its peak since the trigger
   (flow cycling), or the breath's period ends.
4. One trigger per effort: after cycling off the patient breathes out against PEEP
   until the next effort, even if P_mus still rises.

An effort too weak to reach the trigger (peak P_mus < V / C + R Q_trigger at every step
of inspiration: with the lung empty, P_mus < R Q_trigger, 0.2 cmH2O at R 6 and
2 L/min) is an ineffective effort: no support that breath, only the patient's own
small breath. Without an effort (``muscle_pressure`` 0) the flow is never inspiratory:
no breath, apnoea.

What reaches the diaphragm (``active``, ``passive``, in cmH2O, applied by
:func:`taichi_diaphragm.drivers.compute_control` over the loaded area):

- active: P_mus, the diaphragm's own contraction, pulling it caudally;
- passive: the pleural-side push of the inflated lung, (C / C_cw) x
  (PEEP + max(0, V / C - P_mus)): of the elastic pressure the patient did not make,
  the chest wall's share E_cw / E_rs = C / C_cw (the lung's own elastance absorbs the
  rest), so a stiff lung passes less of it to the diaphragm. C < C_cw always
  (1/C = 1/C_L + 1/C_cw): :class:`~taichi_diaphragm.config.VentilationParams` refuses
  a C at or above C_cw.

Default values for a healthy adult, and where they were read (secondary teaching
sources, checked 2026-12-13; ``physiology.md`` has none of them):

- C = 0.1 L/cmH2O, respiratory system: "in a spontaneously breathing individual, the
  total compliance is about 0.1 L/cmH2O", range 0.05-0.17; intubated patients with
  normal lungs 0.035-0.05 up to 0.1 (respiratory-care textbook excerpt,
  jiuxin-med.com/html/2019/2/1347.html); "in mechanically ventilated patients with
  normal lungs, the respiratory system's compliance is 50-100 mL/cmH2O"
  (rnshicu.org/topic/pressure).
- C_cw = 0.2 L/cmH2O: lung and chest wall about 200 mL/cmH2O each, in series (elastances
  add) to a total of 100 mL/cmH2O (getoncourse.ai, "combined respiratory system
  compliance"; vivianimbriotis.com/primary/compliance).
- R = 2.5 cmH2O s/L: "in intubated and mechanically ventilated patients with normal
  lungs, the resistance is 1-8 cmH2O/L/s" (rnshicu.org/topic/compliance).

Predicted body weight and the lung-protective settings follow ARDSNet 2000
(``physiology.md`` section 4).
"""
from __future__ import annotations

from dataclasses import dataclass

from .config import BreathingParams, VentilationParams
from .drivers import PHASE_EPS, drive, peak_phase


def predicted_body_weight(height_cm: float, sex: str) -> float:
    """ARDSNet: 50 (male) or 45.5 (female) + 0.91 (height - 152.4), kg."""
    return (50.0 if sex == "male" else 45.5) + 0.91 * (height_cm - 152.4)


def tidal_volume_l(v: VentilationParams) -> float:
    return v.tidal_volume_ml_per_kg * predicted_body_weight(v.height, v.sex) / 1000.0


@dataclass
class LungState:
    """The lung after a step (volume in L above end-expiration, pressures in cmH2O)."""

    volume: float = 0.0
    flow: float = 0.0
    p_vent: float = 0.0       # airway pressure above PEEP
    p_mus: float = 0.0
    active: float = 0.0
    passive: float = 0.0
    peak_flow: float = 0.0    # pressure support: since the trigger
    support_on: bool = False
    triggered: bool = False   # pressure support: this breath's effort triggered it
    inspiring: bool = False   # the step was in the breath's inspiratory time


class LungModel:
    """Integrates the equation of motion with the simulation's time step."""

    def __init__(self):
        self.state = LungState()

    def reset(self) -> None:
        self.state = LungState()

    def step(self, v: VentilationParams, b: BreathingParams, phase: float, dt: float,
             new_breath: bool) -> LungState:
        """Advance by ``dt`` to breath ``phase`` (in [0, 1)); ``new_breath`` at a boundary."""
        s = self.state
        if new_breath:
            s.peak_flow, s.support_on, s.triggered = 0.0, False, False
        ti = peak_phase(b.waveform, b.ie_ratio)
        # phase is where the step ends: the step that ends a breath wraps to 0 (the last of
        # its expiration, not inspiration), and the one ending at ti is the last of
        # inspiration, both up to rounding in the running phase (advance_phase's)
        inspiring = s.inspiring = PHASE_EPS < phase < ti + PHASE_EPS
        p_mus = v.muscle_pressure * drive(phase, b.waveform, b.ie_ratio)
        t_insp = ti * b.period
        p_vent = 0.0
        if v.mode == "volume_control" and inspiring:
            vt, sfrac = tidal_volume_l(v), phase / ti
            q = {"square": vt / t_insp, "ramp": 2.0 * vt / t_insp * sfrac,
                 "decelerating": 2.0 * vt / t_insp * (1.0 - sfrac)}[v.flow_waveform]
            p_vent = s.volume / v.compliance + v.resistance * q - p_mus
        else:
            if v.mode == "pressure_control" and inspiring:
                p_vent = v.inspiratory_pressure
            elif v.mode == "pressure_support":
                if s.support_on:
                    if s.peak_flow > 0 and s.flow < v.cycle_off_fraction * s.peak_flow:
                        s.support_on = False      # flow cycling
                elif not s.triggered and inspiring:
                    # the flow the patient's effort alone draws, P_vent = 0
                    own = (p_mus - s.volume / v.compliance) / v.resistance
                    if own >= v.trigger_flow / 60.0:
                        s.support_on = s.triggered = True      # flow trigger
                        s.peak_flow = 0.0
                p_vent = v.support_pressure if s.support_on else 0.0
            q = (p_vent + p_mus - s.volume / v.compliance) / v.resistance
        s.volume = max(s.volume + dt * q, -1.0)
        s.flow = q
        s.peak_flow = max(s.peak_flow, q)
        s.p_vent, s.p_mus = p_vent, p_mus
        s.active = p_mus
        cw_share = v.compliance / v.chest_wall_compliance   # < 1: config refuses C >= C_cw
        s.passive = cw_share * (v.peep + max(0.0, s.volume / v.compliance - p_mus))
        return s
