"""The cameras of the ``hsr`` and ``fetch`` drivers: registered RGB-D pairs from the head camera (and a top-down
one, where the robot side offers it), posed in the bed frame by tf at the image's stamp.

:class:`Perception` is a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`.
"""

from __future__ import annotations

import numpy as np

from bedtask.errors import ConfigError, DriverFault, NoTopCamera
from bedtask.learning.bags import intrinsics_from_info
from bedtask.types import Observation, Pose

from .transport import wait_until


def decode_image(msg, what: str) -> np.ndarray:
    """An ``sensor_msgs/Image`` as an array (:func:`bedtask.learning.bags.decode_image`, the one decoder for live
    images and recorded ones): ``rgb8``/``bgr8`` -> HxWx3 uint8 RGB, ``16UC1`` (mm) and ``32FC1`` (m) -> HxW
    float32 metres with 0 for no return.  Another encoding, or a malformed image, is a :class:`DriverFault`."""
    from bedtask.learning.bags import IMAGE_ENCODINGS
    from bedtask.learning.bags import decode_image as decode

    try:
        return decode(msg, what, IMAGE_ENCODINGS)
    except ConfigError as exc:
        raise DriverFault(str(exc)) from None


class Perception:
    """The robot's cameras (a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`)."""

    def _capture(self, rgb_topic: str, depth_topic: str, info_topic: str, newer_than: float | None):
        """A registered RGB-D pair newer than ``newer_than``: the newest colour image and the depth image whose
        stamp is nearest to it (within 50 ms), with intrinsics and the camera's frame."""
        m, to = self._msgs, self.iface.timeouts.sensor
        rgb_msg = self.t.wait_message(rgb_topic, m.Image, newer_than, to)
        stamp = rgb_msg.header.stamp.to_sec()
        depth_cache = self.t.latest(depth_topic, m.Image)

        def paired():
            best = min(depth_cache.messages(), key=lambda sm: abs(sm[0] - stamp), default=None)
            return best[1] if best is not None and abs(best[0] - stamp) <= 0.05 else None

        depth_msg = wait_until(paired, to, f"no message on {depth_topic} stamped with the colour image", self.t)
        info = self.t.wait_message(info_topic, m.CameraInfo, None, to, keep=1)
        rgb = decode_image(rgb_msg, rgb_topic)
        depth = decode_image(depth_msg, depth_topic)
        intr = intrinsics_from_info(info)
        if rgb.shape[:2] != (intr.height, intr.width) or depth.shape != rgb.shape[:2]:
            raise DriverFault(f"{rgb_topic}: image {rgb.shape[1]}x{rgb.shape[0]} and depth {depth.shape[1]}x"
                              f"{depth.shape[0]} do not match {info_topic} ({intr.width}x{intr.height})")
        frame = rgb_msg.header.frame_id
        T_map_cam = self.t.transform(self.iface.map_frame, frame, stamp, to)
        T_bed_cam = np.linalg.inv(self.T_map_bed) @ T_map_cam
        pose = Pose(T_bed_cam[:3, 3].copy(), T_bed_cam[:3, :3].copy())
        return rgb, depth, intr, pose, {"stamp": stamp, "frame_id": frame}

    def observe(self) -> Observation:
        if self._side is None:
            raise DriverFault("the head camera is pointed at the bed only when the robot stands at a side")
        i = self.iface
        rgb, depth, intr, pose, info = self._capture(i.camera_rgb, i.camera_depth, i.camera_info, self._settled)
        obs = Observation(rgb=rgb, depth=depth, intrinsics=intr, camera_pose=pose, robot=self.name,
                          side=self._side, timestamp=self.robot_time, info=info)
        if self._dry is not None:
            self._dry.observed(obs)  # the picture of the next grasp's plan is drawn over it
        return obs

    def observe_top(self) -> Observation:
        if not self.top_ns:
            raise NoTopCamera(f"{self.robot}: no top-down camera configured (set run.drivers.{self.robot}.top_camera "
                              "or the /bedtask/top_camera parameter): coverage is not measured")
        ns = self.top_ns
        rgb, depth, intr, pose, info = self._capture(f"{ns}/rgb/image_raw", f"{ns}/depth/image_raw",
                                                     f"{ns}/rgb/camera_info", self._settled)
        info["camera"] = "top"
        return Observation(rgb=rgb, depth=depth, intrinsics=intr, camera_pose=pose, robot=self.name, side=None,
                           timestamp=self.robot_time, info=info)
