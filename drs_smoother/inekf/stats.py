"""What a filter run counted: data faults it handled and what it did, as one typed record the
command line prints (`notes`), never hidden."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class SupportCounts:
    """Gao & Gu's single-support-foot model: jumps at support switches, re-initialisations of the point."""

    switches: int
    reinit: int


@dataclass(frozen=True)
class ColumnCounts:
    """One column per foot on the ground: touchdowns (columns added), lift-offs (marginalised)."""

    touchdowns: int
    liftoffs: int
    max_columns: int


@dataclass(frozen=True)
class FilterStats:
    """Counters of one filter run (all trials share them)."""

    imu_gaps: int = 0                       # IMU intervals over 5x the nominal period (propagated through)
    max_imu_gap_s: float = 0.0
    kinematics_before_imu: int = 0          # kinematics samples before the first IMU sample (skipped)
    kinematics_missing: int = 0             # foot samples without kinematics (feet out of contact)
    fallback_steps: int = 0                 # propagation steps whose v~d came from the surface twist
    updates_position: int = 0               # leg-kinematics measurements applied
    updates_orientation: int = 0            # sole/surface-normal measurements applied
    orientation_before_surface: int = 0     # orientation measurements skipped before any surface sample
    nis_sum: float = 0.0                    # sum over the updates of the trials' mean NIS
    nis_dof: int = 0                        # innovation dimensions summed over the updates
    late_rejected: dict = field(default_factory=dict)   # per stream: arrivals after their time was applied
    contact_flickers_ignored: int = 0       # contact-flag changes shorter than the debounce time
    contacts: SupportCounts | ColumnCounts | None = None
    updates_camera: int = 0                 # camera base-pose measurements applied
    camera_before_imu: int = 0              # camera base poses before the first IMU sample (skipped)
    contacts_rejected: int = 0              # leg-kinematics updates the contact gate rejected (contact_gate_nis)
    contacts_suspect: int = 0               # applied ones with a position NIS over kinematics.SUSPECT_NIS (40)
    contacts_reanchored: int = 0            # contact points re-anchored after contact_gate_reanchor rejections in a row
    contacts_held: int = 0                  # support feet held through a dropped flag (no other foot down)
    contacts_landed_elsewhere: int = 0      # held feet whose first update failed the check: re-initialised
    touchdowns_deferred: int = 0            # flags raised on a moving foot (touchdown_speed_m_s): support waited
    contacts_doubted: int = 0               # measured contacts of probability below 0.5 (contact_probability)
    # per innovation kind (the kinds' INNOVATIONS): (NIS sum, log det S sum, rows), the trials' mean
    innovations: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)   # counters of kinds that have no field here, by name

    @property
    def nis_per_dof(self) -> float:
        """Normalised innovation squared per innovation dimension (about 1 when the noise model fits)."""
        return self.nis_sum / self.nis_dof if self.nis_dof else float("nan")

    def nis_by_kind(self) -> dict[str, float]:
        """NIS per innovation row for each measurement kind that had updates (about 1 when its noise fits)."""
        return {k: nis / rows for k, (nis, _, rows) in self.innovations.items() if rows}

    def innovation_log_likelihood(self) -> float:
        """The Gaussian log-likelihood of every innovation, -1/2 sum (NIS + log det S + rows log 2 pi)."""
        import math
        return -0.5 * sum(nis + logdet + rows * math.log(2 * math.pi) for nis, logdet, rows in self.innovations.values())

    @property
    def late_rejected_total(self) -> int:
        return sum(self.late_rejected.values())

    def notes(self) -> list[str]:
        """The faults handled and the contact model's work, one phrase each (empty: nothing to say)."""
        notes = []
        if self.updates_position == 0:
            notes.append("no leg-kinematics update at all (contacts.csv never has a foot in contact, or no kinematics): "
                         "position and velocity are the IMU's dead reckoning and grow without bound")
        if self.imu_gaps:
            notes.append(f"{self.imu_gaps} IMU gaps (longest {self.max_imu_gap_s:.3f} s: propagated through with the held sample, the covariance grown by the motion it did not measure)")
        if self.contact_flickers_ignored:
            notes.append(f"{self.contact_flickers_ignored} contact flickers shorter than the debounce ignored")
        if self.fallback_steps:
            notes.append(f"{self.fallback_steps} steps without a foot-velocity sample used the surface twist")
        if self.camera_before_imu:
            notes.append(f"{self.camera_before_imu} camera base poses before the first IMU sample skipped")
        if self.kinematics_before_imu:
            notes.append(f"{self.kinematics_before_imu} kinematics samples before the first IMU sample skipped")
        if self.kinematics_missing:
            notes.append(f"{self.kinematics_missing} foot samples without kinematics (feet out of contact)")
        if self.orientation_before_surface:
            notes.append(f"{self.orientation_before_surface} orientation measurements before the first surface "
                         "sample skipped")
        if self.contacts_rejected:
            notes.append(f"{self.contacts_rejected} leg-kinematics updates rejected by the contact gate (a slip or a false "
                         f"contact; {self.contacts_reanchored} contact points re-anchored from the kinematics after "
                         "rejections in a row)")
        if self.contacts_suspect:
            notes.append(f"{self.contacts_suspect} leg-kinematics updates applied far outside their covariance (position "
                         "NIS over 40): slips or false contact flags? the contact gate (contact_gate_nis, --contact-gate "
                         "11.3) rejects such updates")
        if self.contacts_held:
            notes.append(f"{self.contacts_held} support-foot flags dropped with no other foot down: the foot held, its "
                         f"point checked when the flag returned ({self.contacts_landed_elsewhere} landed elsewhere: "
                         "re-initialised)")
        if self.touchdowns_deferred:
            notes.append(f"{self.touchdowns_deferred} contact flags raised on a foot moving faster than the touchdown "
                         "speed: it took support only once still, if at all")
        if self.contacts_doubted:
            notes.append(f"{self.contacts_doubted} leg-kinematics updates of a contact doubted (probability below 0.5 "
                         "from the sole's speed relative to the surface and the foot's force): its point given a "
                         "slip's process noise")
        if self.late_rejected_total:
            notes.append(f"{self.late_rejected_total} measurements arrived too late and were rejected")
        c = self.contacts
        if isinstance(c, ColumnCounts):
            notes.append(f"{c.touchdowns} touchdowns, {c.liftoffs} lift-offs, up to {c.max_columns} contact columns")
        elif isinstance(c, SupportCounts) and c.reinit > 1:
            notes.append(f"support point re-initialised {c.reinit - 1} times after losing contact")
        return notes
