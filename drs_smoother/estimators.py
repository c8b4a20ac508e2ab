"""The names of the estimators the study compares: the filter's variants, the two smoothers and the
GTSAM peers (a light module: the command line lists them without importing the estimators)."""
from __future__ import annotations

FILTER_VARIANTS = ("proposed", "position-only", "static-contact")
SMOOTHERS = ("fixed-lag", "batch")
PEERS = ("gtsam-legged-iekf", "gtsam-legged-fls")
ESTIMATORS = FILTER_VARIANTS + SMOOTHERS + PEERS
