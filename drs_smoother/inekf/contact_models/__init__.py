"""The filter's contact models: which contact points the state carries and how they change.

- support_foot.py: the single support foot of Gao & Gu's DRS filter, carried over a support switch by
  the identity jump (`--contacts support`, the default on two feet);
- columns.py: one column per foot on the ground, added at touchdown and marginalised at lift-off
  (Hartley et al.'s augmentation, `--contacts all`).
The rules run in the compiled kinematics update (kinds/kinematics.py); these modules hold their
compiled steps, their Python descriptions and their schedules over a log.
"""
from .columns import CONTACT_MODELS, STEP_TYPES  # noqa: F401
