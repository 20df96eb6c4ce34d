<?xml version="1.0"?>
<!--
  fj165: serial 6-axis model of a 165 kg-payload articulated robot (reach 2.67 m to the
  wrist centre), for fj_control. Dynamics only: no visuals or collisions.

  Every dimension, mass and inertia is derived in docs/robot_model.md. Conventions:
  - All joint frames are parallel to base_link at q = 0 (no rpy anywhere), so the zero
    pose is: upper arm vertical, forearm horizontal along +x, flange facing +x.
  - axis1 about z (vertical); axis2, axis3, axis5 about y (positive = arm/forearm/wrist
    pitches forward and down); axis4 and axis6 about x (along the forearm / flange).
  - Limits: position from config/robot.yaml position_limits, velocity from max_velocity,
    effort = peak motor torque x gear ratio (link side).
  - Link inertias are solid-box approximations about the centre of mass; link1 is a
    composite (cast frame, two drive units, balancer/counterweight).
  - The robot of the paper has a parallelogram linkage for axis 3; this is a serial
    equivalent (the forearm is driven directly by axis 3).
-->
<robot name="fj165">
  <!-- Floor mount; the fixed foot (about 300 kg) does not move and is not modelled. -->
  <link name="base_link"/>

  <!-- axis1 bearing 0.35 m above the floor. -->
  <joint name="axis1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.35" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141593" upper="3.141593" velocity="1.919862" effort="15000"/>
  </joint>
  <!-- Rotating column, 500 kg: cast frame 320 kg (box 1.0 x 0.9 x 0.6 at z 0.15), axis-2 and
       axis-3 drive units 2 x 50 kg at (0.30, +-0.45, 0.325), counterweight/balancer 80 kg at
       (-0.60, 0, 0.35). Izz about axis1 = 109.9 kg m^2 (radius of gyration 0.47 m). -->
  <link name="link1">
    <inertial>
      <origin xyz="-0.036 0 0.217" rpy="0 0 0"/>
      <mass value="500"/>
      <inertia ixx="59.0472" ixy="0" ixz="3.144" iyy="79.7617" iyz="0" izz="109.248"/>
    </inertial>
  </link>

  <!-- Shoulder: 0.30 m ahead of axis1, 0.675 m above the floor. -->
  <joint name="axis2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.3 0 0.325" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.047198" upper="1.32645" velocity="1.745329" effort="26400"/>
  </joint>
  <!-- Upper arm, 190 kg, box 0.35 x 0.45 x 1.35, centre of mass 0.50 m up the arm. -->
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <mass value="190"/>
      <inertia ixx="32.0625" ixy="0" ixz="0" iyy="30.7958" iyz="0" izz="5.14583"/>
    </inertial>
  </link>

  <!-- Elbow: upper arm 1.15 m. -->
  <joint name="axis3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 1.15" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.054326" upper="1.22173" velocity="1.745329" effort="9000"/>
  </joint>
  <!-- Elbow housing with the axis-4/5/6 motors at its rear, 80 kg, box 0.6 x 0.45 x 0.45. -->
  <link name="link3">
    <inertial>
      <origin xyz="-0.05 0 0.15" rpy="0 0 0"/>
      <mass value="80"/>
      <inertia ixx="2.7" ixy="0" ixz="0" iyy="3.75" iyz="0" izz="3.75"/>
    </inertial>
  </link>

  <!-- axis4 runs along the forearm, 0.20 m above axis3 (elbow offset); its origin is placed
       at the front of the elbow housing, 0.35 m ahead of axis3. -->
  <joint name="axis4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.35 0 0.2" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-5.235988" upper="5.235988" velocity="3.141593" effort="2400"/>
  </joint>
  <!-- Forearm tube, 40 kg, box 0.85 x 0.25 x 0.25. -->
  <link name="link4">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="40"/>
      <inertia ixx="0.416667" ixy="0" ixz="0" iyy="2.61667" iyz="0" izz="2.61667"/>
    </inertial>
  </link>

  <!-- Wrist centre: forearm 1.20 m from axis3 along axis4. -->
  <joint name="axis5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.85 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.181662" upper="2.181662" velocity="3.141593" effort="2400"/>
  </joint>
  <!-- Wrist housing, 30 kg, box 0.3 x 0.25 x 0.25. -->
  <link name="link5">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="30"/>
      <inertia ixx="0.3125" ixy="0" ixz="0" iyy="0.38125" iyz="0" izz="0.38125"/>
    </inertial>
  </link>

  <!-- Flange 0.215 m from the wrist centre; the link6 frame is the flange frame (x = normal). -->
  <joint name="axis6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.215 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.108652" upper="6.108652" velocity="4.537856" effort="1000"/>
  </joint>
  <!-- Flange disc, 5 kg, box 0.04 x 0.25 x 0.25 just behind the flange face. -->
  <link name="link6">
    <inertial>
      <origin xyz="-0.02 0 0" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.0520833" ixy="0" ixz="0" iyy="0.0267083" iyz="0" izz="0.0267083"/>
    </inertial>
  </link>

  <!-- Rated payload, 165 kg: a 0.40 (along the flange normal) x 0.43 x 0.43 m block bolted
       to the flange, centre of mass 0.20 m from the flange. The payload frame is at that
       centre of mass and is the tool point of fj_control.core.robot_model. -->
  <joint name="payload_mount" type="fixed">
    <parent link="link6"/>
    <child link="payload"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
  <link name="payload">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="165"/>
      <inertia ixx="5.08475" ixy="0" ixz="0" iyy="4.74238" iyz="0" izz="4.74238"/>
    </inertial>
  </link>
</robot>
