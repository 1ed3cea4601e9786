"""The simulated car, roads, drivers and CAN sensors: ground truth for gradientd.

Independent of the estimator side of the package on purpose (a test checks the
imports): it is a different, richer model of the same car.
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
