"""The simulated cars, roads, drivers and CAN sensors: ground truth for gradientd.

Independent of the estimator side of the package on purpose (a test walks the imports):
a different and richer model of the paper's Jaguar XKR and of other cars, so that scores
mean something.

What it models (the estimator's flat-road model has none of the starred items):
- road (road.py): gradient over arc length from segments (level, ramps, hills, crests,
  vertical curves), speed bumps, small undulation*; elevation = integral of sin(grade);
  a geographic trace (geo.py): a start point and a heading profile of straights,
  clothoids and arcs along the arc length, so latitude/longitude follow the driven
  distance and altitude the road's elevation;
- cars (cars.py): the XKR (4.2 l V8, 5-speed automatic), a BMW 330i (ZF 8HP 8-speed
  automatic), a VW Golf 1.4 TSI with a 7-speed dry dual-clutch DSG (gear signal with or
  without a shift flag) and a Honda Civic with a belt CVT, each from published data
  (mass, ratios, final drive, tyres, torque and power) plus estimates where no data sheet
  goes; every scenario runs with every car;
- engine (powertrain.py, engine.py): full-load curve, closed-throttle drag, torque lag, idle
  governor, accessory loads the ECU torque does not include* (alternator, A/C compressor
  variable or cycling, transmission pump);
- torque converter: pump capacity k(SR) w_e^2, torque ratio falling to 1 at the coupling
  point, overrun, a slipping then locking lock-up clutch*;
- stepped automatic (automatic.py), any number of gears: shift schedule with hysteresis,
  kickdown (skip downshifts on the 8-speed), shifts with a clutch fill / torque phase
  (shift in progress from the start, torque handed over) and an inertia phase under
  closed-loop clutch control with an ECU torque cut*, garage shifts N->D/R; mesh
  efficiency per gear and direction of power flow*, input spin losses*, reverse;
- dual clutch (dct.py): two clutches and input shafts (both shafts' inertia turn with the
  wheels*), launch and creep on a slipping clutch under engine-speed control*, powershifts
  with a torque phase (handover) and an inertia phase (upshift torque cut, downshift blip),
  the clutch opening before the engine stalls; the gear signal reports the engaged gear,
  the target gear or a shift flag;
- CVT (cvt.py): converter + lock-up, a ratio that follows a primary-speed target with a lag
  and rate limits, the ratio's rate loading the input inertia*, belt efficiency by ratio*,
  a large clamping-pump load*, forward clutch fill on N->D;
- body (car.py, body.py): rotating inertia of engine, turbine, propshaft and wheels, so the
  equivalent mass differs by gear*; rolling resistance rising with speed*, aero drag on
  the air speed with wind and gusts*, wheel-side mechanical drag; brakes with push-out
  pressure, progression and speed fade* (gain not the paper's kb); static friction at
  standstill; suspension pitch under acceleration; energy booked per power flow;
- drivers (driver.py): a human following limits, bumps and stops (anticipation, noise),
  an ACC behind a lead car, a stop-and-go queue, scripted coastdown/braking/reverse/
  passenger stops, the ESC's hill-start assist on the cars that have it;
- sensors (sensors.py): every DBC message at its cycle time with phase, clock drift,
  jitter and arbitration delay; ECU torque with gain/offset/operating-point errors and
  noise*; four wheel speeds with radius errors, tyre slip on the driven axle, tone-wheel
  runout, noise and a zero below 1.2 km/h*; engine and gearbox input speed and slip; the
  gear as GearPosition (the paper's codes, XKR) and GearEngaged (any gearbox); the CVT's
  ratio; brake pressure; the inclinometer (specific force, pitch, vibration, mounting
  offset); dropouts; all quantised to the DBC;
- the ESC accelerometer (accelerometer.py): specific force dv/dt + g sin(theta) with body
  pitch, the vertical-curve and lever-arm terms, mounting offset and bias with drift
  (the car's own), road and engine vibration, the sensor's low-pass, noise, 0.01 m/s^2,
  20 ms, a valid bit with fault windows;
- GNSS (gnss.py): 10 Hz position, altitude, fix quality, satellites and accuracy with a
  wandering metre-level error (altitude worse), loss of fix holding the last position.

One loop (car.py `simulate`) integrates every car: road, driver, brakes, engine, forces,
pitch and the recorded row are written once; the gearbox is a `Transmission` (automatic.py
`SteppedAutomatic`, dct.py `DualClutch`, cvt.py `Cvt`) chosen by the type of its
parameters, so that a new gearbox is one class.  The parameters of a car and its gearbox
(CarParams, DctParams, CvtParams), the drive's Environment and the per-step Record are in
types.py.

Random streams: the original drives' streams (plan, driver, car, sensors, weather) never
change; the geographic trace, each added message (CVT, ESC, GNSS) and a repeated run's
variation have streams of their own (scenarios.py), so adding them left every existing
drive bit-identical (tests/sim/test_sim_invariance.py).

Not modelled: driveline torsional compliance (shuffle), tyre/driveline warm-up, lateral
dynamics and cornering drag (the trace's curves are geometry only), cold-start behaviour.

Scenarios (scenarios.py): calibration drives (coastdown, braking tests, mixed drives with
the inclinometer), the paper's evaluation drives, the issue #6 variants, low-speed and
standstill drives on slopes, and a hilly route for repeated runs (`route_seed`: the same
road with other traffic, drivers, loads and sensors); see `gradientd simulate --list`.
"""

from gradientd.sim.cars import CARS, DEFAULT_CAR, CarSpec, get_car
from gradientd.sim.drive import Drive, MessageTrace, Truth
from gradientd.sim.scenarios import (
    CALIBRATION,
    EVALUATION,
    SCENARIOS,
    Variant,
    build_drive,
    build_route_runs,
)

__all__ = [
    "CALIBRATION",
    "CARS",
    "DEFAULT_CAR",
    "EVALUATION",
    "SCENARIOS",
    "CarSpec",
    "Drive",
    "MessageTrace",
    "Truth",
    "Variant",
    "build_drive",
    "build_route_runs",
    "get_car",
]
