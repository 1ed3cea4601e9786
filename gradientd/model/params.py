"""Vehicle parameters and estimator settings: typed, frozen, validated once at config load.

`parse_vehicle` reads the ``vehicle:`` section (the paper's flat-road models (1) and (2),
eta of (3), driveline and torque converter); `parse_estimator` reads ``estimator:``
(method, model, speed gate, filter, operating envelope). Every error is a one-line
`ConfigError` naming the file, line and key; unknown keys are refused.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from gradientd.model.plausibility_settings import (
    EngineEnvelope,
    PlausibilitySettings,
    parse_plausibility,
)
from gradientd.samples import MAX_FORWARD_GEARS, Gear, Signal
from gradientd.validate import Section

GRAVITY_MPS2 = 9.80665

# transmission kinds: a torque-converter automatic, dual-clutch, automated manual, manual,
# continuously variable
TRANSMISSIONS = ("automatic", "dct", "amt", "manual", "cvt")
CLUTCH_TRANSMISSIONS = frozenset({"dct", "amt", "manual"})  # no converter: mu = 1
MIN_RATIO, MAX_RATIO = 0.05, 30.0  # physical range of one gear (or CVT) ratio

# Inputs the paper's method cannot do without (and brake_pressure or, on cars without it,
# brake_switch); optional ones only refine mu or check plausibility.
REQUIRED_SIGNALS = frozenset({Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR})
BRAKE_SIGNALS = (Signal.BRAKE_PRESSURE, Signal.BRAKE_SWITCH)  # the first one mapped is used
CONVERTER_SIGNALS = frozenset({Signal.ENGINE_SPEED, Signal.TURBINE_SPEED, Signal.TC_SLIP})

# Used when the signal map gives no timeout for a signal (load_config overwrites these
# with the CAN side's values, derived from DBC cycle times).
DEFAULT_STALENESS_S = 0.5


@dataclass(frozen=True)
class MethodSpec:
    """An estimation method: its streaming factory, batch twin and options parser.

    All are "module:attribute" strings resolved lazily, so this module imports no
    estimator code. factory(vehicle, settings) returns the streaming estimator (push,
    current, counts, reset); batch(samples, vehicle, settings) its numpy twin, if any.
    The options parser, if any, reads ``estimator.<method>:`` as
    ``parse(section, vehicle) -> options`` (stored in EstimatorSettings.options).
    """

    factory: str
    options_parser: str | None = None
    batch: str | None = None


# name -> MethodSpec. A new method adds one entry here or calls register_method() before
# the config is parsed (gradientd.estimation picks by this name only).
METHODS: dict[str, MethodSpec] = {
    "mangan2007": MethodSpec(
        "gradientd.estimation.paper:paper_estimator",
        batch="gradientd.estimation.paper:estimate_batch_paper",
    ),
    # issue #6: gradient jointly with mass and a force bias
    "robust": MethodSpec(
        "gradientd.estimation.robust:robust_estimator",
        "gradientd.estimation.robust:parse_robust",
        "gradientd.estimation.robust:estimate_batch_robust",
    ),
    # issue #13: the force balance fused with the ESC accelerometer
    "fusion": MethodSpec(
        "gradientd.estimation.fusion:fusion_estimator",
        "gradientd.estimation.fusion:parse_fusion",
        "gradientd.estimation.fusion_batch:estimate_batch_fusion",
    ),
}


def register_method(
    name: str, factory: str, options_parser: str | None = None, batch: str | None = None
) -> None:
    """Make `name` a valid ``estimator.method``; the paths are "module:attr" strings."""
    METHODS[name] = MethodSpec(factory, options_parser, batch)


def resolve(path: str) -> Any:
    """Import "module:attribute" and return the attribute."""
    import importlib

    module_name, _, attr = path.partition(":")
    return getattr(importlib.import_module(module_name), attr)


@dataclass(frozen=True)
class TorqueConverter:
    """Converter chart: torque multiplication mu vs speed ratio (turbine / engine speed).

    Below `coupling_speed_ratio` mu is interpolated in the chart (held at the ends);
    at and above it the converter couples (or locks up) and mu = 1.
    """

    speed_ratio: tuple[float, ...] = (0.0, 0.85)
    torque_ratio: tuple[float, ...] = (2.0, 1.0)
    coupling_speed_ratio: float = 0.85


@dataclass(frozen=True)
class VehicleParams:
    """Everything the flat-road models (1), (2) and (3) need, in SI units (bar for brakes).

    Gears are the codes of gradientd.samples.Gear: forward 1..N (N = len(gear_ratios),
    any of 1..16; a CVT has none listed, its drive range is gear 1 with a measured ratio),
    REVERSE, NEUTRAL and SHIFTING. eta_mps2 has one value per forward gear (a CVT: one).
    """

    mass_kg: float
    coastdown_a_n: float
    coastdown_b_n_per_mps: float
    coastdown_c_n_per_mps2: float
    rolling_resistance_f: float
    drag_coefficient_cw: float
    frontal_area_m2: float
    air_density_kg_per_m3: float
    brake_coefficient_n_per_bar: float
    gear_ratios: tuple[float, ...]  # forward gears 1..N (empty for a CVT)
    reverse_ratio: float
    final_drive_ratio: float
    tyre_radius_m: float
    converter: TorqueConverter | None  # None: no converter (dct/amt/manual, a CVT without)
    eta_mps2: tuple[float, ...]  # per forward gear 1..N (a CVT: its drive range)
    eta_reverse_mps2: float = 0.0
    eta_shifting_mps2: float = 0.0
    transmission: str = "automatic"
    cvt_ratio_range: tuple[float, float] | None = None  # cvt only: lowest, highest ratio
    engine: EngineEnvelope | None = None
    # Optional richer driveline (gradientd.model.driveline.DrivelineParams; None = the paper's).
    driveline: Any = None
    # The tyres' longitudinal slip per m/s^2 of traction (net tyre force / mass), averaged
    # over the wheels the speed signal averages: 1 / (c_x g), c_x the slip stiffness per
    # unit of wheel load (~15-25 for car tyres: 0.004-0.007). The wheels turn faster
    # than the car moves by that share under drive (slower braking), so a fast change
    # of traction (a kickdown, a lift-off) moves the wheel speed on its own; the front end
    # takes it out of the measured acceleration. 0: not modelled (the paper's)
    tyre_slip_per_mps2: float = 0.0

    @property
    def forward_gears(self) -> int:
        """N, the number of forward gear codes (1 for a CVT's drive range)."""
        return 1 if self.transmission == "cvt" else len(self.gear_ratios)

    def gear_ratio(self, gear: int) -> float:
        """Ratio of a forward gear or reverse; 0.0 for anything else (and a CVT's drive)."""
        if 1 <= gear <= len(self.gear_ratios):
            return self.gear_ratios[gear - 1]
        if gear == Gear.REVERSE:
            return self.reverse_ratio
        return 0.0

    def eta(self, gear: int) -> float:
        """Per-gear acceleration offset eta of eq. (3); 0.0 in neutral and unknown codes."""
        if 1 <= gear <= len(self.eta_mps2):
            return self.eta_mps2[gear - 1]
        if gear == Gear.REVERSE:
            return self.eta_reverse_mps2
        if gear == Gear.SHIFTING:
            return self.eta_shifting_mps2
        return 0.0

    def eta_codes(self) -> tuple[int, ...]:
        """The gear codes that carry an eta fitted from forward driving: 1..N, SHIFTING."""
        return (*range(1, self.forward_gears + 1), int(Gear.SHIFTING))

    def with_eta(self, eta_by_code: Mapping[int, float]) -> VehicleParams:
        """A copy with the eta of the given codes replaced (others kept)."""
        import dataclasses

        fwd = tuple(eta_by_code.get(g, e) for g, e in enumerate(self.eta_mps2, start=1))
        return dataclasses.replace(
            self,
            eta_mps2=fwd,
            eta_reverse_mps2=eta_by_code.get(int(Gear.REVERSE), self.eta_reverse_mps2),
            eta_shifting_mps2=eta_by_code.get(int(Gear.SHIFTING), self.eta_shifting_mps2),
        )


@dataclass(frozen=True)
class FilterSettings:
    """The causal least-squares differentiator (gradientd.estimation.filters.SlopeWindow).

    Its group delay is about window_s / 2 for evenly spaced samples.
    """

    window_s: float = 0.5
    max_samples: int = 64  # cap on samples kept in the window (bounds per-sample cost)


@dataclass(frozen=True)
class EnvelopeSettings:
    """Where the paper's model is trusted (designed for ACC-like driving)."""

    max_brake_bar: float = 25.0  # harder braking than this: OUTSIDE_ENVELOPE
    max_abs_accel_mps2: float = 3.0  # |filtered measured acceleration| above this
    max_abs_grade_deg: float = 25.0  # implausible result: model or input fault
    holdoff_s: float = 0.5  # stays OUTSIDE_ENVELOPE this long after the condition ends
    # the ECU torque above this share of what the engine gives at its speed (full load:
    # a kickdown, an overtake; needs vehicle.engine): the ECU's torque model, the
    # driveline's efficiency and the converter are least known there and no calibration
    # drive covers it (the paper's "hard acceleration"); 0: off
    max_torque_share: float = 0.85
    # the flat-road prediction changing by more than this within one window (a tip-in,
    # a lift-off): the lag-matched force balance then hangs on the torque signal's
    # timing to the wheels (the ECU's estimate leads the cylinders by tens of ms, the
    # tyres and driveline wind up): 1.5 m/s^2 x 30 ms over 0.5 s reads 0.5 deg; 0: off
    max_accel_change_mps2: float = 1.5
    # a torque converter (engine and turbine speed mapped) in a state its capacity,
    # learned online, does not know: an unseen speed ratio below the coupling point, the
    # torque not what the capacity says (gradientd.estimation.converter); False: off
    converter_states: bool = True


def _default_staleness() -> Mapping[Signal, float]:
    return MappingProxyType({s: DEFAULT_STALENESS_S for s in Signal})


@dataclass(frozen=True)
class EstimatorSettings:
    """How the estimator runs; staleness_s and mapped_signals come from the signal map."""

    method: str = "mangan2007"
    # "coastdown" (eq. 2), "standard" (eq. 1) or "driveline" (eq. 2 + vehicle.driveline)
    model: str = "coastdown"
    speed_gate_mps: float = 8.0
    filter: FilterSettings = field(default_factory=FilterSettings)
    envelope: EnvelopeSettings = field(default_factory=EnvelopeSettings)
    # after the last shifting sample or a forward-gear change; >= window_s clears the window
    shift_holdoff_s: float = 0.5
    # dct/amt/manual: |engine - gearbox input speed| above this is a slipping/open clutch
    max_clutch_slip_rpm: float = 150.0
    plausibility: PlausibilitySettings = field(default_factory=PlausibilitySettings)
    warmup_s: float = 0.5  # continuous filter history needed after a (re)start
    staleness_s: Mapping[Signal, float] = field(default_factory=_default_staleness)
    mapped_signals: frozenset[Signal] = frozenset(Signal)
    options: Any = None  # method-specific options (see MethodSpec.options_parser)

    def staleness(self, signal: Signal) -> float:
        return self.staleness_s.get(signal, DEFAULT_STALENESS_S)


MODELS = ("coastdown", "standard", "driveline")


def _positive(section: Section, key: str, **kw: Any) -> float:
    return section.number(key, gt=0.0, **kw)


def _gear_key(section: Section, key: Any, n: int, what: str) -> int:
    """A forward-gear key 1..n of a per-gear mapping, or a clear error."""
    if isinstance(key, bool) or not isinstance(key, int):
        raise section.error(key, f"expected a forward gear 1..{n}, reverse or shifting")
    if not 1 <= key <= n:
        raise section.error(key, f"gear {key} does not exist ({what})")
    return key


def _gear_ratios(section: Section, transmission: str) -> tuple[tuple[float, ...], float]:
    """Forward gears 1..N (consecutive, any N of 1..16) and reverse; a CVT gives reverse only."""
    reverse = section.number("reverse", ge=MIN_RATIO, le=MAX_RATIO)
    keys = [k for k in tuple(section.keys()) if k != "reverse"]
    if transmission == "cvt":
        if keys:
            raise section.error(
                keys[0], "a cvt's forward ratio is measured (see cvt_ratio_range): give only "
                "reverse"
            )  # fmt: skip
        section.finish()
        return (), reverse
    for k in keys:
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_FORWARD_GEARS:
            raise section.error(
                k, f"expected forward gears 1..{MAX_FORWARD_GEARS} and reverse, got {k!r}"
            )
    n = len(keys)
    if n == 0:
        raise section.error("reverse", "expected at least forward gear 1")
    for g in range(1, n + 1):
        if g not in section:
            raise section.error(g, f"forward gears must be 1..{n} without a gap: {g} is missing")
    ratios = tuple(section.number(g, ge=MIN_RATIO, le=MAX_RATIO) for g in range(1, n + 1))
    section.finish()
    return ratios, reverse


def _converter(section: Section) -> TorqueConverter:
    sr = section.numbers("speed_ratio", min_len=2)
    tr = section.numbers("torque_ratio", min_len=2)
    if len(sr) != len(tr):
        raise section.error(
            "torque_ratio", f"expected {len(sr)} values (one per speed_ratio), got {len(tr)}"
        )
    for a, b in itertools.pairwise(sr):
        if not b > a:
            raise section.error(
                "speed_ratio", f"expected strictly increasing speed ratios, got {a:g} then {b:g}"
            )
    if sr[0] < 0.0 or sr[-1] > 1.0:
        raise section.error("speed_ratio", "expected speed ratios within 0..1")
    if min(tr) < 1.0 or max(tr) > 5.0:
        raise section.error(
            "torque_ratio",
            f"expected torque multiplication within 1..5, got {min(tr):g}..{max(tr):g}",
        )
    coupling = section.number("coupling_speed_ratio", ge=0.5, le=1.0)
    section.finish()
    return TorqueConverter(sr, tr, coupling)


def _eta(section: Section, n: int, transmission: str) -> tuple[tuple[float, ...], float, float]:
    """eta per forward gear 1..n, reverse and shifting (missing ones: 0)."""
    what = f"{n} forward gear{'s' if n != 1 else ''}" if transmission != "cvt" else "a cvt: 1"
    for key in tuple(section.keys()):
        if key in ("reverse", "shifting"):
            continue
        if isinstance(key, int) and not isinstance(key, bool) and key > n and key in (6, 7):
            # the paper's positions 6 (reverse) and 7 (shift in progress) of the old form
            raise section.error(
                key,
                f"gear {key} does not exist ({what}); the old positions 6 (reverse) and 7 "
                "(shifting) are now written `reverse:` and `shifting:`",
            )
        _gear_key(section, key, n, what)
    fwd = tuple(section.number(g, 0.0, ge=-2.0, le=2.0) for g in range(1, n + 1))
    reverse = section.number("reverse", 0.0, ge=-2.0, le=2.0)
    shifting = section.number("shifting", 0.0, ge=-2.0, le=2.0)
    section.finish()
    return fwd, reverse, shifting


def _engine(section: Section) -> EngineEnvelope:
    out = EngineEnvelope(
        max_torque_nm=section.number("max_torque_nm", ge=10.0, le=50000.0),
        max_power_kw=section.number("max_power_kw", ge=1.0, le=5000.0),
        max_rpm=section.number("max_rpm", ge=500.0, le=25000.0),
    )
    section.finish()
    return out


# The keys of `vehicle:` that have no default (a CVT's also cvt_ratio_range).
REQUIRED_VEHICLE_KEYS = (
    "mass_kg", "coastdown_a_n", "coastdown_b_n_per_mps", "coastdown_c_n_per_mps2",
    "rolling_resistance_f", "drag_coefficient_cw", "frontal_area_m2", "air_density_kg_per_m3",
    "brake_coefficient_n_per_bar", "gear_ratios", "final_drive_ratio", "tyre_radius_m",
)  # fmt: skip


def missing_vehicle_keys(section: Section) -> list[str]:
    """The keys `parse_vehicle` needs that `section` lacks (for a first check of a mapping
    with a minimal vehicle: what is still to be written)."""
    missing = [k for k in REQUIRED_VEHICLE_KEYS if k not in section]
    if section.raw("transmission", "automatic") == "cvt" and "cvt_ratio_range" not in section:
        missing.append("cvt_ratio_range")
    return missing


def parse_vehicle(section: Section) -> VehicleParams:
    """Parse and validate the ``vehicle:`` section."""
    # Physical ranges (issue #15 item 5): a road vehicle from a light car to a 60 t truck;
    # anything outside is a typo or an attack, refused naming the key.
    mass = section.number("mass_kg", ge=100.0, le=100000.0)
    a = section.number("coastdown_a_n", ge=0.0, le=50000.0)
    b = section.number("coastdown_b_n_per_mps", ge=0.0, le=2000.0)
    c = section.number("coastdown_c_n_per_mps2", ge=0.0, le=100.0)
    f = section.number("rolling_resistance_f", ge=0.0, le=0.2)
    cw = section.number("drag_coefficient_cw", ge=0.0, lt=3.0)
    area = _positive(section, "frontal_area_m2", le=20.0)
    rho = section.number("air_density_kg_per_m3", ge=0.5, le=2.0)
    kb = section.number("brake_coefficient_n_per_bar", ge=0.0, le=100000.0)
    transmission = section.string("transmission", "automatic", choices=TRANSMISSIONS)
    ratios, reverse = _gear_ratios(section.section("gear_ratios"), transmission)
    final = section.number("final_drive_ratio", ge=0.5, le=30.0)
    radius = section.number("tyre_radius_m", ge=0.1, le=2.0)
    cvt_range = None
    if transmission == "cvt":
        lo_hi = section.numbers("cvt_ratio_range", min_len=2)
        if len(lo_hi) != 2 or not MIN_RATIO <= lo_hi[0] < lo_hi[1] <= MAX_RATIO:
            raise section.error(
                "cvt_ratio_range",
                f"expected [lowest, highest] ratio, {MIN_RATIO:g} <= lowest < highest <= "
                f"{MAX_RATIO:g}",
            )
        cvt_range = (lo_hi[0], lo_hi[1])
    elif "cvt_ratio_range" in section:
        raise section.error("cvt_ratio_range", f"only for transmission: cvt, not {transmission}")
    conv: TorqueConverter | None
    if transmission in CLUTCH_TRANSMISSIONS:
        if "torque_converter" in section:
            raise section.error(
                "torque_converter", f"a {transmission} has no torque converter (clutches)"
            )
        conv = None
    elif "torque_converter" in section:
        conv = _converter(section.section("torque_converter"))
    else:
        # an automatic without a chart gets the generic one; a CVT without one has a clutch
        conv = TorqueConverter() if transmission == "automatic" else None
    section.mark_used("torque_converter")
    n = 1 if transmission == "cvt" else len(ratios)
    eta, eta_rev, eta_shift = _eta(section.section("eta_mps2", None), n, transmission)
    engine = _engine(section.section("engine")) if "engine" in section else None
    section.mark_used("engine")
    driveline = None
    if "driveline" in section:  # issue #6's richer driveline, parsed by its module
        parse = resolve("gradientd.model.driveline:parse_driveline")
        driveline = parse(section.section("driveline"), n)
    section.mark_used("driveline")
    slip = section.number("tyre_slip_per_mps2", 0.0, ge=0.0, le=0.05)
    section.finish()
    return VehicleParams(
        mass_kg=mass,
        coastdown_a_n=a,
        coastdown_b_n_per_mps=b,
        coastdown_c_n_per_mps2=c,
        rolling_resistance_f=f,
        drag_coefficient_cw=cw,
        frontal_area_m2=area,
        air_density_kg_per_m3=rho,
        brake_coefficient_n_per_bar=kb,
        gear_ratios=ratios,
        reverse_ratio=reverse,
        final_drive_ratio=final,
        tyre_radius_m=radius,
        converter=conv,
        eta_mps2=eta,
        eta_reverse_mps2=eta_rev,
        eta_shifting_mps2=eta_shift,
        transmission=transmission,
        cvt_ratio_range=cvt_range,
        engine=engine,
        driveline=driveline,
        tyre_slip_per_mps2=slip,
    )


def parse_estimator(section: Section, vehicle: VehicleParams) -> EstimatorSettings:
    """Parse and validate the ``estimator:`` section (every key has a default)."""
    d = EstimatorSettings()
    method = section.string("method", d.method, choices=tuple(METHODS))
    model = section.string("model", d.model, choices=MODELS)
    if model == "driveline":
        if vehicle.driveline is None:
            raise section.error(
                "model", "model 'driveline' needs a vehicle.driveline section, which is missing"
            )
        if method != "mangan2007":
            raise section.error(
                "model",
                f"model 'driveline' is for method mangan2007; {method!r} takes the driveline "
                "from vehicle.driveline itself (use model: coastdown)",
            )
    gate = section.number("speed_gate_mps", d.speed_gate_mps, ge=0.0, le=100.0)

    fs = section.section("filter", None)
    df = FilterSettings()
    flt = FilterSettings(
        window_s=fs.number("window_s", df.window_s, ge=0.05, le=10.0),
        max_samples=fs.integer("max_samples", df.max_samples, ge=3, le=4096),
    )
    fs.finish()

    es = section.section("envelope", None)
    de = EnvelopeSettings()
    env = EnvelopeSettings(
        max_brake_bar=es.number("max_brake_bar", de.max_brake_bar, gt=0.0, le=1000.0),
        max_abs_accel_mps2=es.number("max_abs_accel_mps2", de.max_abs_accel_mps2, gt=0.0, le=20.0),
        max_abs_grade_deg=es.number("max_abs_grade_deg", de.max_abs_grade_deg, gt=0.0, le=90.0),
        holdoff_s=es.number("holdoff_s", de.holdoff_s, ge=0.0, le=10.0),
        max_torque_share=es.number("max_torque_share", de.max_torque_share, ge=0.0, le=2.0),
        max_accel_change_mps2=es.number(
            "max_accel_change_mps2", de.max_accel_change_mps2, ge=0.0, le=100.0
        ),
        converter_states=es.boolean("converter_states", de.converter_states),
    )
    es.finish()

    holdoff = section.number("shift_holdoff_s", d.shift_holdoff_s, ge=0.0, le=10.0)
    clutch = section.number("max_clutch_slip_rpm", d.max_clutch_slip_rpm, gt=0.0, le=5000.0)
    warmup = section.number("warmup_s", d.warmup_s, ge=0.0, le=60.0)

    plausibility = parse_plausibility(section.section("plausibility", None))

    spec = METHODS[method]
    options = None
    if spec.options_parser is not None:
        sub = section.section(method, None)
        options = resolve(spec.options_parser)(sub, vehicle)
        sub.finish()
    section.finish()
    return EstimatorSettings(
        method=method,
        model=model,
        speed_gate_mps=gate,
        filter=flt,
        envelope=env,
        shift_holdoff_s=holdoff,
        max_clutch_slip_rpm=clutch,
        plausibility=plausibility,
        warmup_s=warmup,
        options=options,
    )
