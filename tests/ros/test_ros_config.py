"""The ROS drivers' configuration and decoding, without a ROS master: names overridable from YAML with one-line
errors, images in every encoding the robots publish, and nothing of ROS imported until a driver is built."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bedtask.errors import ConfigError, DriverFault
from bedtask_drivers.ros.grasp import smoothstep_inverse
from bedtask_drivers.ros.perception import decode_image, intrinsics_from_info
from bedtask_drivers.ros.robots import FETCH_INTERFACE, HSR_INTERFACE
from bedtask_drivers.ros.settings import Motion, bed_pose_matrix

REPO = Path(__file__).resolve().parents[2]
BEDTASK = str(Path(sys.executable).with_name("bedtask"))


def test_names_default_to_what_the_robots_ship():
    assert HSR_INTERFACE.arm_action == "/hsrb/arm_trajectory_controller/follow_joint_trajectory"
    assert HSR_INTERFACE.arm_joints == ("arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint",
                                        "wrist_roll_joint")
    assert HSR_INTERFACE.camera_depth == "/hsrb/head_rgbd_sensor/depth_registered/image_rect_raw"
    assert FETCH_INTERFACE.arm_action == "/arm_with_torso_controller/follow_joint_trajectory"
    assert FETCH_INTERFACE.gripper_action == "/gripper_controller/gripper_action"
    assert FETCH_INTERFACE.arm_joints[0] == "torso_lift_joint" and len(FETCH_INTERFACE.arm_joints) == 8


def test_every_name_is_overridable_and_a_wrong_one_is_one_line():
    hsr = HSR_INTERFACE.with_overrides({"camera_rgb": "/my/rgb", "timeouts": {"sensor": 2}, "arm_joints": ["a", "b"]})
    assert hsr.camera_rgb == "/my/rgb" and hsr.timeouts.sensor == 2.0 and hsr.arm_joints == ("a", "b")
    assert hsr.camera_depth == HSR_INTERFACE.camera_depth
    for bad, words in [({"camera_rbg": "/x"}, "unknown ROS setting 'camera_rbg'"),
                       ({"arm_joints": "arm_lift_joint"}, "arm_joints must be a list of names"),
                       ({"timeouts": {"sensr": 1}}, "timeouts"), ({"gripper_kind": "magnet"}, "gripper_kind"),
                       ({"finger_open": "wide"}, "finger_open must be a number")]:
        with pytest.raises(ConfigError, match=words) as info:
            HSR_INTERFACE.with_overrides(bad)
        assert "\n" not in str(info.value)


def test_motion_settings_and_the_bed_pose_are_checked():
    assert Motion.from_params("hsr", {"stop_force": 5}).stop_force == 5.0
    with pytest.raises(ConfigError, match="unknown motion setting 'stop_forc'"):
        Motion.from_params("hsr", {"stop_forc": 5})
    with pytest.raises(ConfigError, match="bed_pose"):
        bed_pose_matrix(None, "hsr")
    with pytest.raises(ConfigError, match=r"\[x, y, yaw\]"):
        bed_pose_matrix([1.0, 2.0], "hsr")
    m = bed_pose_matrix([1.0, 2.0, np.pi / 2], "hsr")
    assert np.allclose(m[:3, 3], [1, 2, 0]) and np.allclose(m[:2, 0], [0, 1])


def test_a_smooth_segment_is_timed_as_the_simulated_pull():
    s = np.linspace(0, 1, 11)
    y = 3 * s**2 - 2 * s**3
    assert np.allclose(smoothstep_inverse(y), s, atol=1e-9)


def _msg(array: np.ndarray, encoding: str, pad: int = 0, bigendian: bool = False):
    h, w = array.shape[:2]
    rows = array.astype(array.dtype.newbyteorder(">" if bigendian else "<")).reshape(h, -1).view(np.uint8)
    rows = np.hstack([rows, np.zeros((h, pad), np.uint8)])
    return SimpleNamespace(encoding=encoding, height=h, width=w, step=rows.shape[1], is_bigendian=int(bigendian),
                           data=rows.tobytes())


def test_images_decode_in_every_encoding_the_robots_publish():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (4, 5, 3), dtype=np.uint8)
    assert np.array_equal(decode_image(_msg(rgb, "rgb8", pad=3), "t"), rgb)
    assert np.array_equal(decode_image(_msg(rgb[..., ::-1].copy(), "bgr8"), "t"), rgb)
    mm = np.array([[0, 1000], [1500, 65535]], np.uint16)
    assert np.allclose(decode_image(_msg(mm, "16UC1"), "t"), [[0, 1.0], [1.5, 65.535]])
    assert np.allclose(decode_image(_msg(mm, "16UC1", bigendian=True), "t"), [[0, 1.0], [1.5, 65.535]])
    m = np.array([[np.nan, 1.25], [np.inf, 0.5]], np.float32)
    depth = decode_image(_msg(m, "32FC1"), "t")
    assert depth.dtype == np.float32 and np.array_equal(depth, np.array([[0, 1.25], [0, 0.5]], np.float32))
    with pytest.raises(DriverFault, match="unsupported image encoding 'yuv422'"):
        decode_image(_msg(rgb, "yuv422"), "t")
    short = _msg(rgb, "rgb8")
    short.data = short.data[:-1]
    with pytest.raises(DriverFault, match="malformed image"):
        decode_image(short, "t")


def test_intrinsics_come_from_camera_info():
    info = SimpleNamespace(width=640, height=480, K=[500.0, 0, 320.5, 0, 501.0, 240.5, 0, 0, 1])
    intr = intrinsics_from_info(info)
    assert (intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height) == (500, 501, 320.5, 240.5, 640, 480)


def test_the_ros_drivers_import_nothing_of_ros_until_built():
    code = textwrap.dedent("""
        import sys
        import bedtask_drivers.ros, bedtask_drivers.ros.driver, bedtask_drivers.ros.robots, \
            bedtask_drivers.ros.transport, bedtask_drivers.ros.bridge.cli
        from bedtask.registry import DRIVERS
        assert {"hsr", "fetch"} <= set(DRIVERS.names())
        bad = [m for m in ("rospy", "actionlib", "tf2_ros", "mujoco", "pinocchio") if m in sys.modules]
        assert not bad, bad
        print("ok")
    """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "ok", proc.stderr


def test_ros_sim_is_a_bedtask_command():
    proc = subprocess.run([BEDTASK, "--help"], capture_output=True, text=True, timeout=60)
    assert "ros-sim" in proc.stdout
    proc = subprocess.run([BEDTASK, "ros-sim", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "--robot" in proc.stdout and "--fault" in proc.stdout


def test_no_master_is_one_line_naming_it(tmp_path):
    """``--driver hsr`` with no roscore running: exit 1 and one line naming the master, within the connect limit."""
    pytest.importorskip("pinocchio")
    from bedtask_drivers.ros.rosenv import missing

    if missing():
        pytest.skip(f"ROS 1 is not installed ({', '.join(missing())}): bash scripts/setup.sh --ros")
    task = tmp_path / "task.yaml"
    task.write_text((REPO / "trees/bed_making.yaml").read_text().replace(
        "  max_ticks: 100000\n", "  max_ticks: 100000\n  drivers:\n    hsr: {timeouts: {connect: 1}}\n", 1))
    env = {"PATH": "/usr/bin:/bin", "ROS_MASTER_URI": "http://127.0.0.1:9", "HOME": str(tmp_path)}
    proc = subprocess.run([BEDTASK, "run", str(task), "--driver", "hsr", "--strategy", "analytic", "--rollouts", "1",
                           "--out", str(tmp_path / "out"), "--quiet"], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "ROS master at http://127.0.0.1:9 does not answer" in lines[0], proc.stderr
