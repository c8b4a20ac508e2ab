"""Robust noise models for the contact factors: a Gaussian model wrapped in GTSAM's Huber M-estimator,
so that a residual beyond k whitened standard deviations (a slip, a false contact) weighs linearly, not
quadratically (noiseModel.Robust; the least-squares solvers reweight it at each linearisation)."""
from __future__ import annotations

import gtsam


def robust(model: gtsam.noiseModel.Base, huber_k: float | None) -> gtsam.noiseModel.Base:
    """model, or model under a Huber loss of threshold huber_k (whitened units) when given."""
    if huber_k is None:
        return model
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(float(huber_k)), model)
