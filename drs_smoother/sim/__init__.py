"""The DRS walking simulator: surface motions, gait, sensors, simulate()."""
from .simulate import SimConfig, simulate, write_simulation  # noqa: F401
from .slips import SlipConfig  # noqa: F401
from .false_contacts import FalseContactConfig  # noqa: F401
