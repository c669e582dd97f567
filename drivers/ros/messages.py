"""The ROS message classes the ``hsr`` and ``fetch`` drivers use, imported once ROS is importable."""

from __future__ import annotations


class Messages:
    """The message classes the drivers use, imported once ROS is importable."""

    def __init__(self) -> None:
        import bedtask_msgs.srv as bedtask_srv
        import control_msgs.msg as control
        import geometry_msgs.msg as geometry
        import move_base_msgs.msg as move_base
        import rospy
        import sensor_msgs.msg as sensor
        import std_msgs.msg as std
        import tmc_control_msgs.msg as tmc
        import trajectory_msgs.msg as trajectory

        self.rospy = rospy
        self.FollowJointTrajectoryAction = control.FollowJointTrajectoryAction
        self.FollowJointTrajectoryGoal = control.FollowJointTrajectoryGoal
        self.GripperCommandAction = control.GripperCommandAction
        self.GripperCommandGoal = control.GripperCommandGoal
        self.GripperApplyEffortAction = tmc.GripperApplyEffortAction
        self.GripperApplyEffortGoal = tmc.GripperApplyEffortGoal
        self.WrenchStamped = geometry.WrenchStamped
        self.MoveBaseAction = move_base.MoveBaseAction
        self.MoveBaseGoal = move_base.MoveBaseGoal
        self.CameraInfo, self.Image, self.JointState = sensor.CameraInfo, sensor.Image, sensor.JointState
        self.Empty = std.Empty
        self.JointTrajectory, self.JointTrajectoryPoint = trajectory.JointTrajectory, trajectory.JointTrajectoryPoint
        self.ResetWorld = bedtask_srv.ResetWorld
