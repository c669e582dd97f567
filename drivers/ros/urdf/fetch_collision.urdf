<?xml version="1.0"?>
<!--
  Primitive collision geometry for the Fetch, for bedtask's collision check (drivers/ros/collision.py).

  The shipped fetch.urdf has no <collision> elements, and the real robot's /robot_description uses
  package://fetch_description/meshes/*_collision.STL meshes (ZebraDevs/fetch_ros, fetch_description/robots/
  fetch.urdf) that cannot be resolved without the robot's packages.  These shapes stand in for them: each
  <collision> below is added to the URDF link of the same name when that link has none.  Frames, lengths and
  offsets are the URDF's own joint origins (fetch.urdf):

  - the arm from the shoulder to the palm, and the head: Fetch's own collision spheres, as published in
    fetch_moveit_config/config/link_spheres.yaml (ZebraDevs/fetch_ros; radius 0.0625-0.09 m on the arm, three
    0.10 m spheres on the head, nine 0.05 m spheres on the palm behind the finger pads);
  - base: a cylinder of radius 0.28 m (fetch_navigation's costmap robot_radius is 0.30 m with its margin), up
    to the torso's fixed mount (torso_fixed_joint, z 0.377 m);
  - the torso: torso_lift_link a 0.15 x 0.24 m column (its front 4.5 cm ahead of the joint, behind the shoulder
    housing and the tucked gripper) from its origin up to the shoulder mount
    (shoulder_pan_joint, z 0.349 m) and past it to the head mount (head_pan_joint, z 0.603 m);
  - each finger a pad 0.06 m long along the approach (x), 0.03 m tall, 0.012 m thick, outside its joint's
    origin (r/l_gripper_finger_joint at y +-0.015425 m, sliding outwards along +-y as the gripper opens); the
    published finger spheres (0.015 m, reaching 0.042 m past gripper_link) would put the closed fingertips
    below the blanket layer at every grasp, so the pads keep the finger's own length.
  The finger links (l/r_gripper_finger_link) are the ones allowed to touch the blanket.
-->
<robot name="fetch_collision">
  <link name="base_link">
    <collision name="base_body"><origin xyz="0 0 0.185" rpy="0 0 0"/><geometry><cylinder radius="0.28" length="0.37"/></geometry></collision>
  </link>
  <link name="torso_lift_link">
    <collision name="torso"><origin xyz="-0.075 0 0.28" rpy="0 0 0"/><geometry><box size="0.15 0.24 0.62"/></geometry></collision>
  </link>
  <link name="head_tilt_link">
    <collision name="head_tilt_0"><origin xyz="-0.01 -0.065 0" rpy="0 0 0"/><geometry><sphere radius="0.1"/></geometry></collision>
    <collision name="head_tilt_1"><origin xyz="-0.01 0 0" rpy="0 0 0"/><geometry><sphere radius="0.1"/></geometry></collision>
    <collision name="head_tilt_2"><origin xyz="-0.01 0.065 0" rpy="0 0 0"/><geometry><sphere radius="0.1"/></geometry></collision>
  </link>
  <link name="shoulder_pan_link">
    <collision name="shoulder_pan_0"><origin xyz="0 0 -0.13" rpy="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
    <collision name="shoulder_pan_1"><origin xyz="0 0 -0.07" rpy="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
    <collision name="shoulder_pan_2"><origin xyz="0 0 -0.005" rpy="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
    <collision name="shoulder_pan_3"><origin xyz="0.02 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.075"/></geometry></collision>
    <collision name="shoulder_pan_4"><origin xyz="0.117 0 0.06" rpy="0 0 0"/><geometry><sphere radius="0.09"/></geometry></collision>
  </link>
  <link name="shoulder_lift_link">
    <collision name="shoulder_lift_0"><origin xyz="0.075 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
    <collision name="shoulder_lift_1"><origin xyz="0.14 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
  </link>
  <link name="upperarm_roll_link">
    <collision name="upperarm_roll_0"><origin xyz="-0.015 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
    <collision name="upperarm_roll_1"><origin xyz="0.055 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
    <collision name="upperarm_roll_2"><origin xyz="0.13 -0.035 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
    <collision name="upperarm_roll_3"><origin xyz="0.13 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
    <collision name="upperarm_roll_4"><origin xyz="0.13 0.035 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
  </link>
  <link name="elbow_flex_link">
    <collision name="elbow_flex_0"><origin xyz="0.08 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
    <collision name="elbow_flex_1"><origin xyz="0.14 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
  </link>
  <link name="forearm_roll_link">
    <collision name="forearm_roll_0"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
    <collision name="forearm_roll_1"><origin xyz="0.06 -0.035 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
  </link>
  <link name="wrist_flex_link">
    <collision name="wrist_flex_0"><origin xyz="0 -0.045 0" rpy="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
    <collision name="wrist_flex_1"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
    <collision name="wrist_flex_2"><origin xyz="0 0.025 0" rpy="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
    <collision name="wrist_flex_3"><origin xyz="0.0675 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
  </link>
  <link name="wrist_roll_link">
    <collision name="wrist_roll_0"><origin xyz="-0.005 0 0" rpy="0 0 0"/><geometry><sphere radius="0.0625"/></geometry></collision>
  </link>
  <link name="gripper_link">
    <collision name="gripper_0"><origin xyz="-0.125 0.032 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision name="gripper_1"><origin xyz="-0.125 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision name="gripper_2"><origin xyz="-0.125 -0.032 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision name="gripper_3"><origin xyz="-0.09 0.032 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision name="gripper_4"><origin xyz="-0.09 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision name="gripper_5"><origin xyz="-0.09 -0.032 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision name="gripper_6"><origin xyz="-0.055 0.032 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision name="gripper_7"><origin xyz="-0.055 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision name="gripper_8"><origin xyz="-0.055 -0.032 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="l_gripper_finger_link">
    <collision name="l_finger"><origin xyz="0 -0.006 0" rpy="0 0 0"/><geometry><box size="0.06 0.012 0.03"/></geometry></collision>
  </link>
  <link name="r_gripper_finger_link">
    <collision name="r_finger"><origin xyz="0 0.006 0" rpy="0 0 0"/><geometry><box size="0.06 0.012 0.03"/></geometry></collision>
  </link>
</robot>
