"""The estimators' options as enums (a light module: the command line lists them without importing the
estimators). Each is a string enum: its members compare equal to the strings of the command line and of
the sidecars (`Variant.PROPOSED == "proposed"`), and `Option.of(value, setting)` turns a string into a
member or refuses it naming the setting."""
from __future__ import annotations

from enum import Enum

from .errors import SettingError


class Option(str, Enum):
    __str__ = str.__str__               # the value, as enum.StrEnum (Python 3.11) has it
    __format__ = str.__format__

    @classmethod
    def of(cls, value, setting: str):
        """The member for value (a member or its string), or a SettingError naming setting and the choices."""
        try:
            return cls(value)
        except ValueError:
            raise SettingError(setting, f"unknown {cls.__doc__.split(':')[0].lower()} '{value}' "
                                        f"(choose from {', '.join(cls.names())})") from None

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(m.value for m in cls)


class Variant(Option):
    """Variant: the filter's measurement model."""

    PROPOSED = "proposed"               # Gao & Gu's: DRS process model + leg-kinematics position + sole orientation
    POSITION_ONLY = "position-only"     # DRS process model + position
    STATIC_CONTACT = "static-contact"   # Hartley et al.'s: the foot still (v~d = 0), position only


class ContactPolicy(Option):
    """Policy: the contact model, the contact columns of the state."""

    SUPPORT = "support"                 # Gao & Gu's single support foot, an identity jump at a switch
    ALL = "all"                         # one column per foot on the ground (added at touchdown, removed at lift-off)


class SmootherMode(Option):
    """Smoother mode: offline over the whole log or a sliding window."""

    BATCH = "batch"
    FIXED_LAG = "fixed-lag"


class EstimatesOutput(Option):
    """Estimates output: which of a fixed-lag smoother's estimates of a keyframe is reported."""

    ONLINE = "online"                   # the estimate when the keyframe arrived
    LAGGED = "lagged"                   # its estimate when it leaves the window (lag s later)


class Covariances(Option):
    """Covariances: the smoothers' marginal covariances (the std columns)."""

    MARGINALS = "marginals"
    NONE = "none"

    @classmethod
    def of(cls, value, setting: str = "covariances"):
        """As Option.of; True and False stand for MARGINALS and NONE."""
        if isinstance(value, bool):
            return cls.MARGINALS if value else cls.NONE
        return super().of(value, setting)
