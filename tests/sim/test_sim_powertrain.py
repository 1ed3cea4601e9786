import itertools

import numpy as np

from gradientd.sim.powertrain import (
    ConverterParams,
    GearboxParams,
    choose_gear,
    converter_mu,
    converter_torques,
    downshift_speed_kph,
    upshift_speed_kph,
)


def test_converter_multiplies_below_coupling_and_couples_above():
    c = ConverterParams()
    assert abs(converter_mu(c, 0.0) - c.mu_stall) < 1e-12
    srs = np.linspace(0, c.coupling_sr, 50)
    mus = [converter_mu(c, s) for s in srs]
    assert all(m1 >= m2 for m1, m2 in itertools.pairwise(mus))
    assert all(m > 1.0 for m in mus[:-1])
    assert all(converter_mu(c, s) == 1.0 for s in np.linspace(c.coupling_sr, 1.2, 20))


def test_converter_never_creates_energy():
    c = ConverterParams()
    for we in np.linspace(50, 600, 30):
        for wt in np.linspace(0, 700, 40):
            tp, tt = converter_torques(c, we, wt)
            assert tp * we - tt * wt >= -1e-9


def test_converter_torque_ratio_from_speeds():
    c = ConverterParams()
    tp, tt = converter_torques(c, 200.0, 80.0)
    assert tp > 0 and tt / tp > 1.3  # launch: multiplication
    tp, tt = converter_torques(c, 200.0, 190.0)
    assert tt == tp  # coupling range
    tp, tt = converter_torques(c, 150.0, 170.0)
    assert tp < 0 and tt < 0  # overrun drives the engine


def test_shift_schedule_has_hysteresis():
    g = GearboxParams()
    for gear in range(2, 6):
        for pedal in (0.0, 0.3, 0.7, 1.0):
            assert downshift_speed_kph(g, gear, pedal) < upshift_speed_kph(g, gear - 1, pedal) - 5
    assert choose_gear(g, 3, 60.0, 0.2) == 4
    assert choose_gear(g, 4, 60.0, 0.2) == 4
    assert choose_gear(g, 4, 30.0, 0.2) == 3
