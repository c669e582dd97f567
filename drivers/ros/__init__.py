"""The Toyota HSR and the Fetch over ROS 1, and the simulated bed behind their ROS interfaces.

* :mod:`~bedtask_drivers.ros.driver` — drivers ``hsr`` and ``fetch``: :class:`bedtask.Manipulator` over the robots'
  own controllers, cameras and tf (rospy, actionlib, tf2);
* :mod:`~bedtask_drivers.ros.robots` — each robot's topic, action and frame names (overridable from YAML);
* :mod:`~bedtask_drivers.ros.kinematics` — inverse kinematics over the robot's URDF (Pinocchio);
* :mod:`~bedtask_drivers.ros.transport` — the ROS plumbing, every wait bounded;
* :mod:`~bedtask_drivers.ros.bridge` — ``bedtask ros-sim``: the MuJoCo bed served as the robots' ROS API;
* :mod:`~bedtask_drivers.ros.rosenv`, :mod:`~bedtask_drivers.ros.genmsgs` — making Debian's ROS 1 and the
message packages
  Debian lacks (``control_msgs``, ``tmc_control_msgs``, generated at set-up) importable.

Importing this package needs neither ROS nor MuJoCo; building a driver needs ROS.
"""
