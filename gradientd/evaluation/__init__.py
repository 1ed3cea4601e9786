"""Scores on simulated drives: the evaluation suite (suite: MAE, within +/-1 deg, recovery,
against the inclinometer benchmark) and the single-signal sensor faults (faults)."""
