<?xml version="1.0"?>
<!--
  Primitive collision geometry for the HSR-B, for bedtask's collision check (drivers/ros/collision.py).

  The shipped hsrb.urdf has no <collision> elements, and the real robot's /robot_description uses
  package://hsrb_meshes/... STL meshes (hsr-project/hsrb_description, urdf/*/*.urdf.xacro) that cannot be
  resolved without the robot's packages.  These shapes stand in for them: each <collision> below is added to
  the URDF link of the same name when that link has none.  Frames, lengths and offsets are the URDF's own
  joint origins (hsrb.urdf, from hsrb_description robots/hsrb4s.urdf); cross-sections are estimates from the
  published body size, rounded UP (a conservative, slightly fat robot):

  - base: a cylinder of the body's 430 mm diameter (Yamamoto et al., "Development of Human Support Robot as
    the research platform of a domestic mobile manipulator", ROBOMECH J. 2019); 0.30 m tall, so that the
    shoulder (arm_lift_joint, 0.340 m above base_link at lift 0) rides just above it;
  - the torso column from the base top to torso_lift_joint (0.752 m): 0.13 x 0.16 m behind the arm's lift axis;
  - the head: a box around the stereo cameras (x 0.02, y +-0.07, z 0.061 in head_tilt_link) and the Xtion
    (x -0.080, z 0.215);
  - the arm: arm_flex_link a cylinder over its 0.345 m (arm_roll_joint's origin), 0.05 m radius; the wrist a
    sphere at wrist_flex_joint and a cylinder along wrist_roll_link to hand_palm_joint (0.1405 m);
  - the hand: the palm a box behind the finger joints (hand_l/r_proximal_joint at z -0.0175, y -+0.0245);
    each proximal finger (on hand_*_spring_proximal_link, the finger link the robot's SRDF names; its
    passive spring joint at 0) a cylinder over its 0.07 m (hand_*_mimic_distal_joint), each distal finger spheres
    from its joint to hand_*_finger_tip_frame (x 0.01675, y +-0.01865, z 0.04289), radius 0.012 m.
  The finger links (hand_*_spring_proximal_link, hand_*_distal_link) are the ones allowed to touch the blanket.
-->
<robot name="hsrb_collision">
  <link name="base_link">
    <collision name="base_body"><origin xyz="0 0 0.15" rpy="0 0 0"/><geometry><cylinder radius="0.215" length="0.30"/></geometry></collision>
    <collision name="torso_column"><origin xyz="-0.07 0 0.525" rpy="0 0 0"/><geometry><box size="0.13 0.16 0.45"/></geometry></collision>
  </link>
  <link name="head_tilt_link">
    <collision name="head"><origin xyz="-0.03 0 0.12" rpy="0 0 0"/><geometry><box size="0.16 0.18 0.24"/></geometry></collision>
  </link>
  <link name="arm_lift_link">
    <collision name="shoulder"><origin xyz="0.07 0.05 0.0" rpy="0 0 0"/><geometry><box size="0.16 0.13 0.12"/></geometry></collision>
  </link>
  <link name="arm_flex_link">
    <collision name="upper_arm"><origin xyz="0.0025 0 0.1725" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.345"/></geometry></collision>
  </link>
  <link name="wrist_flex_link">
    <collision name="wrist_joint"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="wrist_roll_link">
    <collision name="wrist"><origin xyz="0 0 0.075" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.12"/></geometry></collision>
  </link>
  <link name="hand_palm_link">
    <collision name="palm"><origin xyz="0 0 -0.035" rpy="0 0 0"/><geometry><box size="0.08 0.10 0.05"/></geometry></collision>
  </link>
  <link name="hand_l_spring_proximal_link">
    <collision name="l_proximal"><origin xyz="0 0 0.035" rpy="0 0 0"/><geometry><cylinder radius="0.012" length="0.07"/></geometry></collision>
  </link>
  <link name="hand_r_spring_proximal_link">
    <collision name="r_proximal"><origin xyz="0 0 0.035" rpy="0 0 0"/><geometry><cylinder radius="0.012" length="0.07"/></geometry></collision>
  </link>
  <link name="hand_l_distal_link">
    <collision name="l_distal_mid"><origin xyz="0.008 0.009 0.021" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry></collision>
    <collision name="l_distal_tip"><origin xyz="0.01675 0.01865 0.04289" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <link name="hand_r_distal_link">
    <collision name="r_distal_mid"><origin xyz="0.008 -0.009 0.021" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry></collision>
    <collision name="r_distal_tip"><origin xyz="0.01675 -0.01865 0.04289" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
</robot>
