"""What ``bedtask ros-sim`` publishes: ``joint_states`` and tf, the head and top-down cameras' images with their
``camera_info`` (sensor noise drawn from the reset's seed), and the red mark's true pixel.

:class:`Publishing` is a part of :class:`~bedtask_drivers.ros.bridge.node.SimBridge`.
"""

from __future__ import annotations

import numpy as np

from bedtask.types import Pose

from ..transport import matrix_quat, planar
from .controllers import STEP


class Publishing:
    """The bridge's topics (a part of :class:`~bedtask_drivers.ros.bridge.node.SimBridge`)."""

    def _sim_camera(self) -> Pose:
        """The head camera's pose, given to the simulated robot too, so that its truth (the nearest free corner,
        its pixel) is the camera's the driver sees through."""
        pose = self.camera_pose()
        self.sim._camera_pose = pose
        return pose

    def _publish_mark(self, ideal_depth: np.ndarray, stamp) -> None:
        """The red-marked corner's truth in the head frame just published (the nearest free corner to the camera:
        the one the labeller is to find)."""
        import json

        if self.pub_mark.get_num_connections() == 0 or self.sim.side is None:
            return
        truth = self.sim.corner_truth(ideal_depth)
        k = truth["nearest"]
        self.pub_mark.publish(self.m.String(data=json.dumps({
            "stamp": stamp.to_sec(), "seed": self.seed, "operator_pulls": self.operator_pulls,
            "uv": truth["uv"][k], "visible": truth["visible"][k], "xyz": truth["xyz"][k]})))

    def _stamp(self):
        return self.rospy.Time.from_sec(self.clock)

    def _publish_state(self, force: bool) -> None:
        # every physics step while the hand holds cloth (a driver watches it), else at 20 Hz
        period = STEP if self.hand.held else 0.05
        if not force and self.clock - self._last_state < period - 1e-9:
            return
        self._last_state = self.clock
        m, stamp = self.m, self._stamp()
        js = m.JointState()
        js.header.stamp = stamp
        js.name = list(self.q)
        js.position = [float(self.q[n]) for n in js.name]
        self.pub_joints.publish(js)
        if self.fault == "tf_stale":
            return
        tfs = [self._tf(self.iface.map_frame, "odom", self.T_map_odom, stamp),
               self._tf("odom", self.iface.base_frame, planar(*self.base), stamp)]
        for parent, child, T in self.model.transforms(self.q):
            tfs.append(self._tf(parent, child, T, stamp))
        self.pub_tf.publish(m.TFMessage(transforms=tfs))

    def _tf(self, parent: str, child: str, T: np.ndarray, stamp):
        t = self.m.TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = parent
        t.child_frame_id = child
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (float(v) for v in T[:3, 3])
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = matrix_quat(T[:3, :3])
        return t

    def _publish_cameras(self) -> None:
        if self.fault == "camera_stop":
            return
        if self.clock - self._last_camera >= self.camera_period:
            self._last_camera = self.clock
            self._publish_head()
        if self.clock - self._last_top >= 2 * self.camera_period:
            self._last_top = self.clock
            self._publish_top()

    def _publish_head(self) -> None:
        sim, stamp = self.sim, self._stamp()
        self.world.set_head_camera(self._sim_camera(), sim.sensor.fovy_deg)
        rgb, ideal = self.world.render("head")
        self._publish_mark(ideal, stamp)
        rng = self._noise_rng(7919)
        depth = sim.sensor.apply(ideal, rng)
        rgb = sim.sensor.apply_rgb(rgb, rng)
        frame = self.facts.image_frame
        self.pub_info.publish(self._info(sim.intrinsics, frame, stamp))
        self.pub_rgb.publish(image_msg(rgb, frame, stamp))
        # the HSR's Xtion gives millimetres (16UC1); the Fetch's driver publishes metres (32FC1)
        self.pub_depth.publish(image_msg(depth, frame, stamp, mm=self.robot == "hsr"))

    def _publish_top(self) -> None:
        stamp = self._stamp()
        rgb, depth = self.world.render("top")
        intr, pose = self.world.top_camera()
        rgb = self.sim.sensor.apply_rgb(rgb, self._noise_rng(7))
        T_bed_cam = np.eye(4)
        T_bed_cam[:3, :3], T_bed_cam[:3, 3] = pose.rotation, pose.position
        frame = "bedtask_top_camera_optical_frame"
        self.pub_tf_static.publish(self.m.TFMessage(transforms=[
            self._tf(self.iface.map_frame, frame, self.T_map_bed @ T_bed_cam, stamp)]))
        self.pub_top_info.publish(self._info(intr, frame, stamp))
        self.pub_top_rgb.publish(image_msg(rgb, frame, stamp))
        self.pub_top_depth.publish(image_msg(depth.astype(np.float32), frame, stamp, mm=False))

    def _noise_rng(self, stream: int) -> np.random.Generator:
        """The sensor noise of every frame until the robot next moves: drawn from the reset's seed and the number
        of motions since, so that the same seed and the same commands give the same images (whichever frame of
        the stream a driver happens to read)."""
        return np.random.default_rng([max(self.seed, 0), stream, self.motion_count])

    def _info(self, intr, frame: str, stamp):
        info = self.m.CameraInfo()
        info.header.stamp = stamp
        info.header.frame_id = frame
        info.width, info.height = int(intr.width), int(intr.height)
        info.distortion_model = "plumb_bob"
        info.D = [0.0] * 5
        info.K = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
        info.R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.P = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        return info


def image_msg(array: np.ndarray, frame: str, stamp, mm: bool = False):
    """A ``sensor_msgs/Image`` of an RGB uint8 image, or of depth in metres as 16UC1 mm or 32FC1 m."""
    from sensor_msgs.msg import Image

    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    msg.height, msg.width = array.shape[:2]
    msg.is_bigendian = 0
    if array.ndim == 3:
        msg.encoding, data = "rgb8", np.ascontiguousarray(array, np.uint8)
    elif mm:
        msg.encoding = "16UC1"
        data = np.clip(np.round(array * 1000.0), 0, 65535).astype("<u2")
    else:
        msg.encoding, data = "32FC1", np.ascontiguousarray(array, "<f4")
    msg.step = int(data.strides[0])
    msg.data = data.tobytes()
    return msg
