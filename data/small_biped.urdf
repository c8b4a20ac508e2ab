<?xml version="1.0"?>
<robot name="small_biped">
  <link name="base_link"><inertial><mass value="6.0"/><origin xyz="0 0 0"/><inertia ixx="0.1172" ixy="0" ixz="0" iyy="0.07625" iyz="0" izz="0.10345"/></inertial></link>
  <joint name="imu_joint" type="fixed"><parent link="base_link"/><child link="imu"/><origin xyz="0.05 -0.02 0.10" rpy="0.1 -0.2 0.3"/></joint>
  <link name="imu"/>
  <joint name="neck_joint" type="fixed"><parent link="base_link"/><child link="neck"/><origin xyz="0.05 0 0.25" rpy="0 0.7 0"/></joint>
  <link name="neck"/>
  <joint name="camera_joint" type="fixed"><parent link="neck"/><child link="camera"/><origin xyz="0.03 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/></joint>
  <link name="camera"/>
  <joint name="left_hip_yaw" type="revolute"><parent link="base_link"/><child link="left_hip_yaw_link"/><origin xyz="0 0.07 -0.06" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_hip_yaw_link"><inertial><mass value="0.288"/><origin xyz="0 0 0"/><inertia ixx="0.0003072" ixy="0" ixz="0" iyy="0.0003072" iyz="0" izz="0.0003072"/></inertial></link>
  <joint name="left_hip_roll" type="revolute"><parent link="left_hip_yaw_link"/><child link="left_hip_roll_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_hip_roll_link"><inertial><mass value="0.288"/><origin xyz="0 0 0"/><inertia ixx="0.0003072" ixy="0" ixz="0" iyy="0.0003072" iyz="0" izz="0.0003072"/></inertial></link>
  <joint name="left_hip_pitch" type="revolute"><parent link="left_hip_roll_link"/><child link="left_hip_pitch_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_hip_pitch_link"><inertial><mass value="0.72"/><origin xyz="0 0 0"/><inertia ixx="0.004134" ixy="0" ixz="0" iyy="0.004134" iyz="0" izz="0.000768"/></inertial></link>
  <joint name="left_knee" type="revolute"><parent link="left_hip_pitch_link"/><child link="left_knee_link"/><origin xyz="0 0 -0.25" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_knee_link"><inertial><mass value="0.48"/><origin xyz="0 0 0"/><inertia ixx="0.002644" ixy="0" ixz="0" iyy="0.002644" iyz="0" izz="0.000288"/></inertial></link>
  <joint name="left_ankle_pitch" type="revolute"><parent link="left_knee_link"/><child link="left_ankle_pitch_link"/><origin xyz="0 0 -0.25" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_ankle_pitch_link"><inertial><mass value="0.144"/><origin xyz="0 0 0"/><inertia ixx="6e-05" ixy="0" ixz="0" iyy="6e-05" iyz="0" izz="6e-05"/></inertial></link>
  <joint name="left_ankle_roll" type="revolute"><parent link="left_ankle_pitch_link"/><child link="left_ankle_roll_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="left_ankle_roll_link"><inertial><mass value="0.192"/><origin xyz="0 0 0"/><inertia ixx="0.0001856" ixy="0" ixz="0" iyy="0.0008" iyz="0" izz="0.0009344"/></inertial></link>
  <joint name="left_sole_joint" type="fixed"><parent link="left_ankle_roll_link"/><child link="left_sole"/><origin xyz="0.01 0 -0.04" rpy="0 0 0"/></joint>
  <link name="left_sole"/>
  <joint name="right_hip_yaw" type="revolute"><parent link="base_link"/><child link="right_hip_yaw_link"/><origin xyz="0 -0.07 -0.06" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_hip_yaw_link"><inertial><mass value="0.288"/><origin xyz="0 0 0"/><inertia ixx="0.0003072" ixy="0" ixz="0" iyy="0.0003072" iyz="0" izz="0.0003072"/></inertial></link>
  <joint name="right_hip_roll" type="revolute"><parent link="right_hip_yaw_link"/><child link="right_hip_roll_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_hip_roll_link"><inertial><mass value="0.288"/><origin xyz="0 0 0"/><inertia ixx="0.0003072" ixy="0" ixz="0" iyy="0.0003072" iyz="0" izz="0.0003072"/></inertial></link>
  <joint name="right_hip_pitch" type="revolute"><parent link="right_hip_roll_link"/><child link="right_hip_pitch_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_hip_pitch_link"><inertial><mass value="0.72"/><origin xyz="0 0 0"/><inertia ixx="0.004134" ixy="0" ixz="0" iyy="0.004134" iyz="0" izz="0.000768"/></inertial></link>
  <joint name="right_knee" type="revolute"><parent link="right_hip_pitch_link"/><child link="right_knee_link"/><origin xyz="0 0 -0.25" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_knee_link"><inertial><mass value="0.48"/><origin xyz="0 0 0"/><inertia ixx="0.002644" ixy="0" ixz="0" iyy="0.002644" iyz="0" izz="0.000288"/></inertial></link>
  <joint name="right_ankle_pitch" type="revolute"><parent link="right_knee_link"/><child link="right_ankle_pitch_link"/><origin xyz="0 0 -0.25" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_ankle_pitch_link"><inertial><mass value="0.144"/><origin xyz="0 0 0"/><inertia ixx="6e-05" ixy="0" ixz="0" iyy="6e-05" iyz="0" izz="6e-05"/></inertial></link>
  <joint name="right_ankle_roll" type="revolute"><parent link="right_ankle_pitch_link"/><child link="right_ankle_roll_link"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.6" upper="2.6" effort="200" velocity="20"/></joint>
  <link name="right_ankle_roll_link"><inertial><mass value="0.192"/><origin xyz="0 0 0"/><inertia ixx="0.0001856" ixy="0" ixz="0" iyy="0.0008" iyz="0" izz="0.0009344"/></inertial></link>
  <joint name="right_sole_joint" type="fixed"><parent link="right_ankle_roll_link"/><child link="right_sole"/><origin xyz="0.01 0 -0.04" rpy="0 0 0"/></joint>
  <link name="right_sole"/>
</robot>
