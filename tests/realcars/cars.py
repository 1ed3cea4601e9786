"""Simulated cars "of the kind" of each shipped real-car config: the simulator's cars
(gradientd.sim.cars) with the real car's gearbox ratios, final drive, mass, tyre and
engine, so that a drive of it exercises that car's config (its gears, its signal ranges).

Only what the config's data sheet gives is changed; everything no data sheet gives
(inertias, losses, converter and clutch behaviour) stays the base car's estimate.
"""

from __future__ import annotations

import dataclasses

from gradientd.sim.cars import CARS, CarSpec
from gradientd.sim.powertrain import rpm_schedule


def like(
    base: str,
    name: str,
    *,
    ratios: tuple[float, ...],
    reverse: float,
    final_drive: float,
    mass_kg: float,
    radius_m: float,
    peak_nm: float,
    max_rpm: float,
    driven_axle: str,
    shift_rpm: tuple[float, float],
) -> CarSpec:
    """The base sim car with another car's published driveline values."""
    spec = CARS[base]
    p = spec.params
    gb = p.gearbox
    n = len(ratios)
    mesh = tuple(gb.mesh_eff[min(i, len(gb.mesh_eff) - 1)] for i in range(n))
    gearbox = dataclasses.replace(
        gb,
        ratios=ratios,
        reverse_ratio=reverse,
        final_drive=final_drive,
        mesh_eff=mesh,
        **rpm_schedule(ratios, final_drive, radius_m * 0.99, *shift_rpm),
    )
    base_peak = max(t for _, t in p.engine.full_load)
    engine = dataclasses.replace(
        p.engine,
        max_rpm=max_rpm,
        full_load=tuple((rpm, t * peak_nm / base_peak) for rpm, t in p.engine.full_load),
    )
    changes: dict = {}
    if p.converter is not None and hasattr(p.converter, "lockup_kph"):
        lu = p.converter.lockup_kph
        from_gear = getattr(p.converter, "lockup_from_gear", 2)
        need = n - from_gear + 1
        changes["converter"] = dataclasses.replace(
            p.converter, lockup_kph=tuple(lu[min(i, len(lu) - 1)] for i in range(need))
        )
    params = dataclasses.replace(
        p,
        mass_kg=mass_kg,
        rolling_radius_m=radius_m * 0.99,
        abs_radius_m=radius_m,
        driven_axle=driven_axle,
        engine=engine,
        gearbox=gearbox,
        **changes,
    )
    driver = dataclasses.replace(spec.driver, mass_kg=mass_kg, engine_peak_nm=peak_nm)
    return dataclasses.replace(spec, name=name, params=params, driver=driver)


SONATA_6AT = like(
    "bmw_330i",
    "sonata_6at",
    ratios=(4.212, 2.637, 1.800, 1.386, 1.000, 0.772),
    reverse=3.385,
    final_drive=3.648,
    mass_kg=1550.0,
    radius_m=0.334,
    peak_nm=241.0,
    max_rpm=6750.0,
    driven_axle="front",
    shift_rpm=(1600.0, 6200.0),
)

BMW_335I_6HP = like(
    "bmw_330i",
    "bmw_335i_6hp",
    ratios=(4.171, 2.340, 1.521, 1.143, 0.867, 0.691),
    reverse=3.403,
    final_drive=3.08,
    mass_kg=1675.0,
    radius_m=0.318,
    peak_nm=400.0,
    max_rpm=7000.0,
    driven_axle="rear",
    shift_rpm=(1400.0, 6500.0),
)

AUDI_A4_8HP = like(
    "bmw_330i",
    "audi_a4_b9_8hp",
    ratios=(4.714, 3.143, 2.106, 1.667, 1.285, 1.000, 0.839, 0.667),
    reverse=3.317,
    final_drive=2.848,
    mass_kg=1725.0,
    radius_m=0.327,
    peak_nm=600.0,
    max_rpm=5000.0,
    driven_axle="rear",  # quattro: the simulator drives one axle
    shift_rpm=(1300.0, 4300.0),
)


def like_cvt(
    base: str,
    name: str,
    *,
    ratio_range: tuple[float, float],
    final_drive: float,
    mass_kg: float,
    radius_m: float,
    peak_nm: float,
    max_rpm: float,
    driven_axle: str,
) -> CarSpec:
    """The base sim CVT car with another CVT car's published values (ratio range, final
    drive, mass, tyre, engine)."""
    spec = CARS[base]
    p = spec.params
    gearbox = dataclasses.replace(p.gearbox, ratio_range=ratio_range, final_drive=final_drive)
    base_peak = max(t for _, t in p.engine.full_load)
    engine = dataclasses.replace(
        p.engine,
        max_rpm=max_rpm,
        full_load=tuple((rpm, t * peak_nm / base_peak) for rpm, t in p.engine.full_load),
    )
    params = dataclasses.replace(
        p,
        mass_kg=mass_kg,
        rolling_radius_m=radius_m * 0.99,
        abs_radius_m=radius_m,
        driven_axle=driven_axle,
        engine=engine,
        gearbox=gearbox,
    )
    driver = dataclasses.replace(spec.driver, mass_kg=mass_kg, engine_peak_nm=peak_nm)
    return dataclasses.replace(spec, name=name, params=params, driver=driver)


# issue #26 item 5: the cars of configs/toyota-rav4-2017-u760e*.yaml, ram-1500-dt-8hp.yaml,
# subaru-outback-2015-cvt.yaml (the Civic's is the simulator's own civic_cvt)
RAV4_U760E = like(
    "bmw_330i",
    "rav4_u760e",
    ratios=(3.300, 1.900, 1.420, 1.000, 0.713, 0.609),
    reverse=4.148,
    final_drive=3.815,
    mass_kg=1635.0,
    radius_m=0.362,
    peak_nm=233.0,
    max_rpm=6500.0,
    driven_axle="front",
    shift_rpm=(1500.0, 6000.0),
)

RAM_1500_8HP = like(
    "bmw_330i",
    "ram_1500_8hp",
    ratios=(4.714, 3.143, 2.106, 1.667, 1.285, 1.000, 0.839, 0.667),
    reverse=3.317,
    final_drive=3.21,
    mass_kg=2395.0,
    radius_m=0.407,
    peak_nm=556.0,
    max_rpm=5800.0,
    driven_axle="rear",
    shift_rpm=(1300.0, 5200.0),
)

OUTBACK_CVT = like_cvt(
    "civic_cvt",
    "outback_cvt",
    ratio_range=(0.570, 3.581),
    final_drive=4.111,
    mass_kg=1705.0,
    radius_m=0.362,
    peak_nm=235.0,
    max_rpm=6000.0,
    driven_axle="front",  # symmetrical AWD: the simulator drives one axle
)
