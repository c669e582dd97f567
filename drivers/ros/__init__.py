"""The Toyota HSR and the Fetch over ROS 1, and the simulated bed behind their ROS interfaces.

* :mod:`~bedtask_drivers.ros.driver` — drivers ``hsr`` and ``fetch``: :class:`bedtask.Manipulator` over the robots'
  own controllers, cameras and tf (rospy, actionlib, tf2), one class made of the parts below:
  :mod:`~bedtask_drivers.ros.settings` (the motion settings, the bed's pose), :mod:`~bedtask_drivers.ros.goals`
  (sending, awaiting and cancelling goals), :mod:`~bedtask_drivers.ros.moves` (planned, timed and checked
  motions; moving to a side), :mod:`~bedtask_drivers.ros.grasp` (the grasp-pull and its plan),
  :mod:`~bedtask_drivers.ros.gripper`, :mod:`~bedtask_drivers.ros.perception` (the cameras),
  :mod:`~bedtask_drivers.ros.episode` (resets and the operator), :mod:`~bedtask_drivers.ros.messages`;
  :mod:`~bedtask_drivers.ros.dryrun` — every motion planned and checked, none sent;
* :mod:`~bedtask_drivers.ros.robots` — each robot's topic, action and frame names (overridable from YAML);
* :mod:`~bedtask_drivers.ros.kinematics` — inverse kinematics over the robot's URDF (Pinocchio), and
  :mod:`~bedtask_drivers.ros.bodies` — each robot's frames, joints, postures and stand-offs;
* :mod:`~bedtask_drivers.ros.transport` — the ROS plumbing, every wait bounded;
* :mod:`~bedtask_drivers.ros.bridge` — ``bedtask ros-sim``: the MuJoCo bed served as the robots' ROS API;
* :mod:`~bedtask_drivers.ros.rosenv`, :mod:`~bedtask_drivers.ros.genmsgs`, :mod:`~bedtask_drivers.ros.systempath`
  — making Debian's ROS 1 and the message packages Debian lacks (``control_msgs``, ``tmc_control_msgs``,
  generated at set-up) importable.

Importing this package needs neither ROS nor MuJoCo; building a driver needs ROS.
"""
