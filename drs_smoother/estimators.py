"""The names of the estimators the study compares: the filter's variants, the two smoothers and the
GTSAM peers (a light module: the command line lists them without importing the estimators)."""
from __future__ import annotations

from .options import SmootherMode, Variant

FILTER_VARIANTS = Variant.names()
SMOOTHERS = (SmootherMode.FIXED_LAG.value, SmootherMode.BATCH.value)
PEERS = ("gtsam-legged-iekf", "gtsam-legged-fls")
ESTIMATORS = FILTER_VARIANTS + SMOOTHERS + PEERS


def variant_for_log(folder) -> tuple[str, str]:
    """(the richest filter variant a walking log supports, why): `proposed` when its kinematics give sole
    orientations (joints.csv through the URDF, or feet.csv with F_qw..F_qz), else `position-only`
    (`static-contact` and `relative` are never chosen for the user). Reads only the files' headers."""
    from pathlib import Path
    from .tables import read_csv_header
    folder = Path(folder)
    if (folder / "joints.csv").is_file():
        return "proposed", "joints.csv gives the sole orientations"
    feet = folder / "feet.csv"
    if feet.is_file() and any(c.endswith("_qw") for c in read_csv_header(feet)):
        return "proposed", "feet.csv has sole orientations"
    return "position-only", "feet.csv has sole positions but no orientations"
