"""The estimation family: one shared front end, methods on top, picked by name.

    front end   gradientd.estimation.frontend (streaming `Estimator`, `FrontRow`, `Method`)
                gradientd.estimation.frontend_batch (its numpy twin, `FrontBatch`)
    methods     gradientd.estimation.paper   ``mangan2007``, Mangan & Wang (2007)
                gradientd.estimation.robust  ``robust``, mass and force bias learned online

A method implements the small `Method` interface (bind, step, reset) on the front end's
rows and never imports another method's names. `make_estimator` and `estimate_batch`
pick the method by ``estimator.method`` through gradientd.model.params.METHODS, the registry
that also lets a new method be added without touching the callers (daemon, replay,
evaluate, calibrate).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from gradientd.estimation.frontend import Estimator, FrontRow, Method
from gradientd.estimation.frontend_batch import BatchResult, FrontBatch, front_end_batch
from gradientd.model.params import METHODS, EstimatorSettings, MethodSpec, VehicleParams, resolve
from gradientd.samples import Sample

__all__ = [
    "BatchResult",
    "Estimator",
    "FrontBatch",
    "FrontRow",
    "Method",
    "estimate_batch",
    "front_end_batch",
    "make_estimator",
]


def _spec(settings: EstimatorSettings) -> MethodSpec:
    try:
        return METHODS[settings.method]
    except KeyError:
        raise ValueError(f"unknown estimator method {settings.method!r}") from None


def make_estimator(vehicle: VehicleParams, settings: EstimatorSettings) -> Any:
    """The streaming estimator of settings.method (push / current / counts / reset)."""
    return resolve(_spec(settings).factory)(vehicle, settings)


def estimate_batch(
    samples: Sequence[Sample], vehicle: VehicleParams, settings: EstimatorSettings
) -> Any:
    """The batch twin of settings.method: arrays with one row per vehicle_speed sample
    (t_s, grade_deg, valid, status, speed_mps, ...), as the streaming estimator's."""
    spec = _spec(settings)
    if spec.batch is None:
        raise ValueError(f"estimator method {settings.method!r} has no batch twin")
    return resolve(spec.batch)(samples, vehicle, settings)
