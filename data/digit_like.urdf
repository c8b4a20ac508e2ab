<?xml version="1.0"?>
<robot name="digit_like">
  <link name="base_link"><inertial><mass value="24.0"/><origin xyz="0 0 0"/><inertia ixx="0.68" ixy="0" ixz="0" iyy="0.305" iyz="0" izz="0.625"/></inertial></link>
  <joint name="imu_joint" type="fixed"><parent link="base_link"/><child link="imu"/><origin xyz="0.02 0 0.05" rpy="0 0 0"/></joint>
  <link name="imu"/>
  <joint name="neck_joint" type="fixed"><parent link="base_link"/><child link="neck"/><origin xyz="0.08 0 0.45" rpy="0 0.7 0"/></joint>
  <link name="neck"/>
  <joint name="camera_joint" type="fixed"><parent link="neck"/><child link="camera"/><origin xyz="0.03 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/></joint>
  <link name="camera"/>
  <joint name="left_hip_yaw" type="revolute"><parent link="base_link"/><child link="left_hip_yaw_link"/><origin xyz="0 0.1 -0.11" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_hip_yaw_link"><inertial><mass value="1.152"/><origin xyz="0 0 0"/><inertia ixx="0.0012288" ixy="0" ixz="0" iyy="0.0012288" iyz="0" izz="0.0012288"/></inertial></link>
  <joint name="left_hip_roll" type="revolute"><parent link="left_hip_yaw_link"/><child link="left_hip_roll_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_hip_roll_link"><inertial><mass value="1.152"/><origin xyz="0 0 0"/><inertia ixx="0.0012288" ixy="0" ixz="0" iyy="0.0012288" iyz="0" izz="0.0012288"/></inertial></link>
  <joint name="left_hip_pitch" type="revolute"><parent link="left_hip_roll_link"/><child link="left_hip_pitch_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_hip_pitch_link"><inertial><mass value="2.88"/><origin xyz="0 0 0"/><inertia ixx="0.043872" ixy="0" ixz="0" iyy="0.043872" iyz="0" izz="0.003072"/></inertial></link>
  <joint name="left_knee" type="revolute"><parent link="left_hip_pitch_link"/><child link="left_knee_link"/><origin xyz="0 0 -0.42" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_knee_link"><inertial><mass value="1.92"/><origin xyz="0 0 0"/><inertia ixx="0.0288" ixy="0" ixz="0" iyy="0.0288" iyz="0" izz="0.001152"/></inertial></link>
  <joint name="left_ankle_pitch" type="revolute"><parent link="left_knee_link"/><child link="left_ankle_pitch_link"/><origin xyz="0 0 -0.42" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_ankle_pitch_link"><inertial><mass value="0.576"/><origin xyz="0 0 0"/><inertia ixx="0.00024" ixy="0" ixz="0" iyy="0.00024" iyz="0" izz="0.00024"/></inertial></link>
  <joint name="left_ankle_roll" type="revolute"><parent link="left_ankle_pitch_link"/><child link="left_ankle_roll_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_ankle_roll_link"><inertial><mass value="0.768"/><origin xyz="0 0 0"/><inertia ixx="0.0008704" ixy="0" ixz="0" iyy="0.003328" iyz="0" izz="0.0037376"/></inertial></link>
  <joint name="left_sole_joint" type="fixed"><parent link="left_ankle_roll_link"/><child link="left_sole"/><origin xyz="0.03 0 -0.06" rpy="0 0 0"/></joint>
  <link name="left_sole"/>
  <joint name="left_foot_imu_joint" type="fixed"><parent link="left_ankle_roll_link"/><child link="left_foot_imu"/><origin xyz="0.07 0.02 -0.035" rpy="0.35 -0.25 1.1"/></joint>
  <link name="left_foot_imu"/>
  <joint name="right_hip_yaw" type="revolute"><parent link="base_link"/><child link="right_hip_yaw_link"/><origin xyz="0 -0.1 -0.11" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_hip_yaw_link"><inertial><mass value="1.152"/><origin xyz="0 0 0"/><inertia ixx="0.0012288" ixy="0" ixz="0" iyy="0.0012288" iyz="0" izz="0.0012288"/></inertial></link>
  <joint name="right_hip_roll" type="revolute"><parent link="right_hip_yaw_link"/><child link="right_hip_roll_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_hip_roll_link"><inertial><mass value="1.152"/><origin xyz="0 0 0"/><inertia ixx="0.0012288" ixy="0" ixz="0" iyy="0.0012288" iyz="0" izz="0.0012288"/></inertial></link>
  <joint name="right_hip_pitch" type="revolute"><parent link="right_hip_roll_link"/><child link="right_hip_pitch_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_hip_pitch_link"><inertial><mass value="2.88"/><origin xyz="0 0 0"/><inertia ixx="0.043872" ixy="0" ixz="0" iyy="0.043872" iyz="0" izz="0.003072"/></inertial></link>
  <joint name="right_knee" type="revolute"><parent link="right_hip_pitch_link"/><child link="right_knee_link"/><origin xyz="0 0 -0.42" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_knee_link"><inertial><mass value="1.92"/><origin xyz="0 0 0"/><inertia ixx="0.0288" ixy="0" ixz="0" iyy="0.0288" iyz="0" izz="0.001152"/></inertial></link>
  <joint name="right_ankle_pitch" type="revolute"><parent link="right_knee_link"/><child link="right_ankle_pitch_link"/><origin xyz="0 0 -0.42" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_ankle_pitch_link"><inertial><mass value="0.576"/><origin xyz="0 0 0"/><inertia ixx="0.00024" ixy="0" ixz="0" iyy="0.00024" iyz="0" izz="0.00024"/></inertial></link>
  <joint name="right_ankle_roll" type="revolute"><parent link="right_ankle_pitch_link"/><child link="right_ankle_roll_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_ankle_roll_link"><inertial><mass value="0.768"/><origin xyz="0 0 0"/><inertia ixx="0.0008704" ixy="0" ixz="0" iyy="0.003328" iyz="0" izz="0.0037376"/></inertial></link>
  <joint name="right_sole_joint" type="fixed"><parent link="right_ankle_roll_link"/><child link="right_sole"/><origin xyz="0.03 0 -0.06" rpy="0 0 0"/></joint>
  <link name="right_sole"/>
  <joint name="right_foot_imu_joint" type="fixed"><parent link="right_ankle_roll_link"/><child link="right_foot_imu"/><origin xyz="0.07 -0.02 -0.035" rpy="0.35 -0.25 1.1"/></joint>
  <link name="right_foot_imu"/>
</robot>
