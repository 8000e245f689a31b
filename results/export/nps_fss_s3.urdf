<?xml version="1.0"?>
<robot name="nps_fss_s3">
  <!-- written by hopplan from problems/nps_fss_s3.toml; planar root included (link 'world', joint 'root'): load with pinocchio.buildModelFromUrdf(path) (no root joint argument) or mujoco.MjModel.from_xml_path(path) -->
  <link name="world" />
  <joint name="root" type="planar">
    <!-- L1 floats on the table: x, y and the heading about z -->
    <parent link="world" />
    <child link="L1" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="L1">
    <inertial>
      <!-- izz: the problem file's inertia_kg_m2 about the CoM; ixx = iyy = izz (planar: only izz acts; equal moments make a valid tensor) -->
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="10.0" />
      <inertia ixx="0.124" ixy="0.0" ixz="0.0" iyy="0.124" iyz="0.0" izz="0.124" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.273 0.273 0.273" />
      </geometry>
    </visual>
  </link>
  <joint name="L1_com_joint" type="fixed">
    <parent link="L1" />
    <child link="L1_com" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
  </joint>
  <link name="L1_com" />
  <link name="L2">
    <inertial>
      <!-- izz: the problem file's inertia_kg_m2 about the CoM; ixx = iyy = izz (planar: only izz acts; equal moments make a valid tensor) -->
      <origin xyz="0.0825 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="1.0" />
      <inertia ixx="0.002" ixy="0.0" ixz="0.0" iyy="0.002" iyz="0.0" izz="0.002" />
    </inertial>
    <visual>
      <origin xyz="0.0825 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.165 0.03 0.03" />
      </geometry>
    </visual>
  </link>
  <joint name="L2_com_joint" type="fixed">
    <parent link="L2" />
    <child link="L2_com" />
    <origin xyz="0.0825 0.0 0.0" rpy="0.0 0.0 0.0" />
  </joint>
  <link name="L2_com" />
  <joint name="q4" type="revolute">
    <!-- limit: AB1's servo: effort = stall torque [N m], velocity = no-load speed [rad/s] (problem [servo]) -->
    <parent link="L1" />
    <child link="L2" />
    <origin xyz="0.2765 -0.025 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.0943951023931953" upper="1.5707963267948966" effort="8.4" velocity="4.712" />
  </joint>
  <link name="L3">
    <inertial>
      <!-- izz: the problem file's inertia_kg_m2 about the CoM; ixx = iyy = izz (planar: only izz acts; equal moments make a valid tensor) -->
      <origin xyz="0.0825 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="1.0" />
      <inertia ixx="0.002" ixy="0.0" ixz="0.0" iyy="0.002" iyz="0.0" izz="0.002" />
    </inertial>
    <visual>
      <origin xyz="0.0825 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.165 0.03 0.03" />
      </geometry>
    </visual>
  </link>
  <joint name="L3_com_joint" type="fixed">
    <parent link="L3" />
    <child link="L3_com" />
    <origin xyz="0.0825 0.0 0.0" rpy="0.0 0.0 0.0" />
  </joint>
  <link name="L3_com" />
  <joint name="q5" type="revolute">
    <!-- limit: the grasp, rigid at its initial angle in hopplan: rated like q4, the toss servo being the only torque source (at rest its moment stays below the stall torque) -->
    <parent link="L2" />
    <child link="L3" />
    <origin xyz="0.165 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="8.4" velocity="4.712" />
  </joint>
  <link name="L4">
    <inertial>
      <!-- izz: the problem file's inertia_kg_m2 about the CoM; ixx = iyy = izz (planar: only izz acts; equal moments make a valid tensor) -->
      <origin xyz="0.1865 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="10.0" />
      <inertia ixx="0.124" ixy="0.0" ixz="0.0" iyy="0.124" iyz="0.0" izz="0.124" />
    </inertial>
    <visual>
      <origin xyz="0.1865 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.273 0.273 0.273" />
      </geometry>
    </visual>
  </link>
  <joint name="L4_com_joint" type="fixed">
    <parent link="L4" />
    <child link="L4_com" />
    <origin xyz="0.1865 0.0 0.0" rpy="0.0 0.0 0.0" />
  </joint>
  <link name="L4_com" />
  <joint name="q6" type="revolute">
    <!-- limit: AB2's arm joint, held (rigid or a spring) in hopplan: rated like q4, the same arm joint on the other vehicle (at rest its moment stays below the stall torque) -->
    <parent link="L3" />
    <child link="L4" />
    <origin xyz="0.165 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.0943951023931953" upper="1.5707963267948966" effort="8.4" velocity="4.712" />
  </joint>
</robot>
