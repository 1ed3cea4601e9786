"""The paper's method (``method: mangan2007``): the front end's force-balance gradient as it is.

Mangan & Wang (2007): g sin(theta) = a_flat - a_meas, a_flat the flat-road prediction of
the coastdown (2) or standard (1) model with the per-gear offset of (3) (or, with
``model: driveline``, of (2) with gradientd.model.driveline's equivalent mass per gear and its
losses), a_meas the derivative of the CAN speed, both through the same lag-matched
window. The front end (gradientd.estimation.frontend) computes exactly that and decides
validity; this method publishes it, 0 where the row is not valid.
"""

from __future__ import annotations

from collections.abc import Sequence

from gradientd.estimation.frontend import Estimator, FrontRow
from gradientd.estimation.frontend_batch import FrontBatch, front_end_batch
from gradientd.model.params import EstimatorSettings, VehicleParams
from gradientd.samples import Estimate, Sample, Status

__all__ = ["PaperMethod", "estimate_batch_paper", "paper_estimator"]

_VALID = Status.VALID


class PaperMethod:
    """The paper's direct inversion: no state of its own."""

    __slots__ = ()

    def __init__(self, vehicle: VehicleParams | None = None, settings: object = None) -> None:
        pass

    def bind(self, front: Estimator) -> None:
        pass

    def reset(self) -> None:
        pass

    def step(self, row: FrontRow) -> Estimate:
        status = row.status
        valid = status is _VALID
        # positional: a frozen dataclass's keyword init is measurably slower per sample
        return Estimate(
            row.t_s,
            row.grade_deg if valid else 0.0,
            valid,
            status,
            row.speed_mps,
            row.accel_measured_mps2,
            row.accel_flat_mps2,
            0.0,
            0.0,
            row.stale_signal,
            row.reason,
            0,
            0.0,
            row.suspect,
        )


def paper_estimator(vehicle: VehicleParams, settings: EstimatorSettings) -> Estimator:
    """The streaming estimator of the paper's method."""
    return Estimator(vehicle, settings, PaperMethod())


def estimate_batch_paper(
    samples: Sequence[Sample], vehicle: VehicleParams, settings: EstimatorSettings
) -> FrontBatch:
    """Batch twin: the numpy front end is the paper's method (grade 0 where not valid)."""
    return front_end_batch(samples, vehicle, settings)
