<?xml version="1.0"?>
<!--
  Primitive collision geometry for the Fetch, for bedtask's collision check (drivers/ros/collision.py).

  The shipped fetch.urdf has no <collision> elements, and the real robot's /robot_description uses
  package://fetch_description/meshes/*_collision.STL meshes (ZebraDevs/fetch_ros, fetch_description/robots/
  fetch.urdf) that cannot be resolved without the robot's packages.  These shapes stand in for them: each
  <collision> below is added to the URDF link of the same name when that link has none.  Frames, lengths and
  offsets are the URDF's own joint origins (fetch.urdf); cross-sections are estimates rounded UP:

  - base: a cylinder of radius 0.28 m (fetch_navigation's costmap robot_radius is 0.30 m with its margin), up
    to the torso's fixed mount (torso_fixed_joint, z 0.377 m);
  - the torso: torso_lift_link a 0.15 x 0.24 m column (its front 4.5 cm ahead of the joint, behind the shoulder
    housing and the tucked gripper) from its origin up to the shoulder mount
    (shoulder_pan_joint, z 0.349 m) and past it to the head mount (head_pan_joint, z 0.603 m);
  - the head: a box around head_tilt_link and the head camera (head_camera_joint, x 0.055 m);
  - the arm: one cylinder per link along its x axis over the next joint's origin (shoulder_lift 0.117 m,
    upperarm_roll 0.219, elbow_flex 0.133, forearm_roll 0.197, wrist_flex 0.1245, wrist_roll 0.1385,
    gripper_axis 0.16645), radius 0.06 m at the shoulder to 0.045 m at the wrist;
  - the gripper: the palm a box behind the finger pads (gripper_link x -0.13 .. -0.03); each finger a pad
    0.06 m long along the approach (x), 0.03 m tall, 0.012 m thick, outside its joint's origin
    (r/l_gripper_finger_joint at y +-0.015425 m, sliding outwards along +-y as the gripper opens).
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
    <collision name="head"><origin xyz="0.02 0 0.02" rpy="0 0 0"/><geometry><box size="0.14 0.28 0.12"/></geometry></collision>
  </link>
  <link name="shoulder_pan_link">
    <collision name="shoulder_pan"><origin xyz="0.06 0 0.03" rpy="0 0 0"/><geometry><sphere radius="0.07"/></geometry></collision>
  </link>
  <link name="shoulder_lift_link">
    <collision name="shoulder_lift"><origin xyz="0.11 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.06" length="0.22"/></geometry></collision>
  </link>
  <link name="upperarm_roll_link">
    <collision name="upperarm"><origin xyz="0.0665 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.055" length="0.133"/></geometry></collision>
  </link>
  <link name="elbow_flex_link">
    <collision name="elbow"><origin xyz="0.0985 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.055" length="0.197"/></geometry></collision>
  </link>
  <link name="forearm_roll_link">
    <collision name="forearm"><origin xyz="0.062 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.05" length="0.1245"/></geometry></collision>
  </link>
  <link name="wrist_flex_link">
    <collision name="wrist_flex"><origin xyz="0.069 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.05" length="0.1385"/></geometry></collision>
  </link>
  <link name="wrist_roll_link">
    <collision name="wrist_roll"><origin xyz="0.03 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.045" length="0.06"/></geometry></collision>
  </link>
  <link name="gripper_link">
    <collision name="palm"><origin xyz="-0.08 0 0" rpy="0 0 0"/><geometry><box size="0.10 0.11 0.06"/></geometry></collision>
  </link>
  <link name="l_gripper_finger_link">
    <collision name="l_finger"><origin xyz="0 -0.006 0" rpy="0 0 0"/><geometry><box size="0.06 0.012 0.03"/></geometry></collision>
  </link>
  <link name="r_gripper_finger_link">
    <collision name="r_finger"><origin xyz="0 0.006 0" rpy="0 0 0"/><geometry><box size="0.06 0.012 0.03"/></geometry></collision>
  </link>
</robot>
