"""The simulated car, roads, drivers and CAN sensors: ground truth for gradientd.

Independent of the estimator side of the package on purpose (a test walks the imports):
a different and richer model of the paper's Jaguar XKR, so that scores mean something.

What it models (the estimator's flat-road model has none of the starred items):
- road (road.py): gradient over arc length from segments (level, ramps, hills, crests,
  vertical curves), speed bumps, small undulation*; elevation = integral of sin(grade);
- engine (powertrain.py): full-load curve, closed-throttle drag, torque lag, idle
  governor, accessory loads the ECU torque does not include* (alternator, A/C compressor
  variable or cycling, transmission pump);
- torque converter: pump capacity k(SR) w_e^2, torque ratio falling to 1 at the coupling
  point, overrun, a slipping then locking lock-up clutch*;
- 5-speed automatic: shift schedule with hysteresis and kickdown, shifts with a clutch
  fill / torque phase (gear signal 7 from the start, torque handed over) and an inertia
  phase under closed-loop clutch control with an ECU torque cut*, garage shifts N->D/R;
  mesh efficiency per gear and direction of power flow*, input spin losses*, reverse;
- body (car.py): rotating inertia of engine, turbine, propshaft and wheels, so the
  equivalent mass differs by gear*; rolling resistance rising with speed*, aero drag on
  the air speed with wind and gusts*, wheel-side mechanical drag; brakes with push-out
  pressure, progression and speed fade* (gain not the paper's kb); static friction at
  standstill; suspension pitch under acceleration; energy booked per power flow;
- drivers (driver.py): a human following limits, bumps and stops (anticipation, noise),
  an ACC behind a lead car, scripted coastdown/braking/reverse/passenger stops;
- sensors (sensors.py): every DBC message at its cycle time with phase, clock drift,
  jitter and arbitration delay; ECU torque with gain/offset/operating-point errors and
  noise*; four wheel speeds with radius errors, tyre slip, tone-wheel runout, noise and a
  zero below 1.2 km/h*; engine/turbine speed and slip; brake pressure; the inclinometer
  (specific force, pitch, vibration, mounting offset); dropouts; all quantised to the DBC.

Not modelled: driveline torsional compliance (shuffle), tyre/driveline warm-up, road
curvature, lateral dynamics, cold-start behaviour.

Scenarios (scenarios.py): calibration drives (coastdown, braking tests, mixed drives with
the inclinometer), the paper's evaluation drives and the issue #6 variants; see
`gradientd simulate --list`.
"""

from gradientd.sim.drive import Drive, MessageTrace, Truth
from gradientd.sim.scenarios import CALIBRATION, EVALUATION, SCENARIOS, Variant, build_drive

__all__ = [
    "CALIBRATION",
    "EVALUATION",
    "SCENARIOS",
    "Drive",
    "MessageTrace",
    "Truth",
    "Variant",
    "build_drive",
]
