#!/usr/bin/env python3
"""Write the project's biped URDFs into data/ (run again after changing a size).

digit_like.urdf: adult-scale (Digit-sized: 0.42 m thigh and shin, 0.20 m
hip width, IMU about 1.0 m above the soles while walking), floating base
with an IMU frame, 6 joints per leg (hip yaw, roll, pitch, knee, ankle
pitch, roll), flat sole frames with z along the sole normal, a neck camera
frame in OpenCV's optical convention looking 40 deg down.

small_biped.urdf: a differently sized model (0.25 m segments) whose IMU
frame is offset and rotated from the root link, for the kinematics tests.
"""
from __future__ import annotations

import argparse
from pathlib import Path


def _inertial(mass: float, size: tuple[float, float, float]) -> str:
    x, y, z = size
    ixx, iyy, izz = (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)
    return (f'<inertial><mass value="{mass}"/><origin xyz="0 0 0"/>'
            f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>')


def _fixed(name: str, parent: str, child: str, xyz: str, rpy: str = "0 0 0") -> str:
    return (f'  <joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/></joint>\n  <link name="{child}"/>\n')


def biped_urdf(name: str, hip_width: float, hip_drop: float, thigh: float, shin: float,
               foot_height: float, sole_forward: float, imu_xyz: str, imu_rpy: str,
               neck_xyz: str, mass: float) -> str:
    """URDF text of a 12-joint biped; lengths in metres, mass in kg."""
    out = [f'<?xml version="1.0"?>\n<robot name="{name}">\n',
           f'  <link name="base_link">{_inertial(0.5 * mass, (0.25, 2 * hip_width + 0.1, 0.3))}</link>\n',
           _fixed("imu_joint", "base_link", "imu", imu_xyz, imu_rpy),
           _fixed("neck_joint", "base_link", "neck", neck_xyz, "0 0.7 0"),
           _fixed("camera_joint", "neck", "camera", "0.03 0 0", "-1.5707963267948966 0 -1.5707963267948966")]
    seg = 0.04 * mass
    for side, sign in (("left", 1), ("right", -1)):
        chain = [
            ("hip_yaw", "0 0 1", f"0 {sign * hip_width / 2} {-hip_drop}", 0.6, (0.08, 0.08, 0.08)),
            ("hip_roll", "1 0 0", "0 0 0", 0.6, (0.08, 0.08, 0.08)),
            ("hip_pitch", "0 1 0", "0 0 0", 1.5, (0.08, 0.08, thigh)),
            ("knee", "0 1 0", f"0 0 {-thigh}", 1.0, (0.06, 0.06, shin)),
            ("ankle_pitch", "0 1 0", f"0 0 {-shin}", 0.3, (0.05, 0.05, 0.05)),
            ("ankle_roll", "1 0 0", "0 0 0", 0.4, (0.22, 0.1, foot_height)),
        ]
        parent = "base_link"
        for joint, axis, xyz, mfrac, size in chain:
            child = f"{side}_{joint}_link"
            out.append(f'  <joint name="{side}_{joint}" type="revolute"><parent link="{parent}"/>'
                       f'<child link="{child}"/><origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>'
                       f'<limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>\n')
            out.append(f'  <link name="{child}">{_inertial(round(mfrac * seg, 4), size)}</link>\n')
            parent = child
        out.append(_fixed(f"{side}_sole_joint", parent, f"{side}_sole", f"{sole_forward} 0 {-foot_height}"))
    out.append("</robot>\n")
    return "".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "data")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "digit_like.urdf").write_text(biped_urdf(
        "digit_like", hip_width=0.20, hip_drop=0.11, thigh=0.42, shin=0.42, foot_height=0.06,
        sole_forward=0.03, imu_xyz="0.02 0 0.05", imu_rpy="0 0 0", neck_xyz="0.08 0 0.45", mass=48.0))
    (args.out / "small_biped.urdf").write_text(biped_urdf(
        "small_biped", hip_width=0.14, hip_drop=0.06, thigh=0.25, shin=0.25, foot_height=0.04,
        sole_forward=0.01, imu_xyz="0.05 -0.02 0.10", imu_rpy="0.1 -0.2 0.3", neck_xyz="0.05 0 0.25", mass=12.0))
    print(f"wrote {args.out / 'digit_like.urdf'} and {args.out / 'small_biped.urdf'}")


if __name__ == "__main__":
    main()
