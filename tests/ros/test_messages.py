"""The ROS message packages generated from drivers/ros/msg/: checksums equal upstream's (a real robot refuses a
connection otherwise), generation is idempotent and safe in parallel, messages travel through a real roscore, and
require_ros() names what is missing when ROS is absent."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bedtask_drivers.ros.genmsgs import MSG_ROOT, PACKAGES, STAMP, action_to_msgs

GENACTION = Path("/usr/lib/actionlib_msgs/genaction.py")

# The MD5 sums of the upstream ROS 1 types (control_msgs 1.5.x as on Noetic/Melodic; tmc_control_msgs 1.0.0 of the
# HSR).  FollowJointTrajectoryActionGoal, GripperCommandActionGoal and GripperApplyEffortActionGoal were checked
# against the robots' published values; the others follow from the same definitions.
UPSTREAM_MD5 = {
    "control_msgs/FollowJointTrajectoryAction": "bc4f9b743838566551c0390c65f1a248",
    "control_msgs/FollowJointTrajectoryActionGoal": "cff5c1d533bf2f82dd0138d57f4304bb",
    "control_msgs/FollowJointTrajectoryActionResult": "c4fb3b000dc9da4fd99699380efcc5d9",
    "control_msgs/FollowJointTrajectoryActionFeedback": "d8920dc4eae9fc107e00999cce4be641",
    "control_msgs/FollowJointTrajectoryGoal": "69636787b6ecbde4d61d711979bc7ecb",
    "control_msgs/FollowJointTrajectoryResult": "493383b18409bfb604b4e26c676401d2",
    "control_msgs/FollowJointTrajectoryFeedback": "10817c60c2486ef6b33e97dcd87f4474",
    "control_msgs/GripperCommandAction": "950b2a6ebe831f5d4f4ceaba3d8be01e",
    "control_msgs/GripperCommandActionGoal": "aa581f648a35ed681db2ec0bf7a82bea",
    "control_msgs/GripperCommandActionResult": "143702cb2df0f163c5283cedc5efc6b6",
    "control_msgs/GripperCommandActionFeedback": "653dff30c045f5e6ff3feb3409f4558d",
    "control_msgs/GripperCommandGoal": "86fd82f4ddc48a4cb6856cfa69217e43",
    "control_msgs/GripperCommandResult": "e4cbff56d3562bcf113da5a5adeef91f",
    "control_msgs/GripperCommandFeedback": "e4cbff56d3562bcf113da5a5adeef91f",
    "control_msgs/PointHeadAction": "7252920f1243de1b741f14f214125371",
    "control_msgs/PointHeadActionGoal": "b53a8323d0ba7b310ba17a2d3a82a6b8",
    "control_msgs/PointHeadActionResult": "1eb06eeff08fa7ea874431638cb52332",
    "control_msgs/PointHeadActionFeedback": "33c9244957176bbba97dd641119e8460",
    "control_msgs/PointHeadGoal": "8b92b1cd5e06c8a94c917dc3209a4c1d",
    "control_msgs/PointHeadResult": "d41d8cd98f00b204e9800998ecf8427e",
    "control_msgs/PointHeadFeedback": "cce80d27fd763682da8805a73316cab4",
    "control_msgs/JointTolerance": "f544fe9c16cf04547e135dd6063ff5be",
    "control_msgs/GripperCommand": "680acaff79486f017132a7f198d40f08",
    "control_msgs/JointTrajectoryControllerState": "10817c60c2486ef6b33e97dcd87f4474",
    "tmc_control_msgs/GripperApplyEffortAction": "c423f45a57a4bd933059c6babdbbf82d",
    "tmc_control_msgs/GripperApplyEffortActionGoal": "43355ef33a9f9ba5d26e50a3cc6e60bd",
    "tmc_control_msgs/GripperApplyEffortActionResult": "c8050366033f4a05957c542c452c8c73",
    "tmc_control_msgs/GripperApplyEffortActionFeedback": "f09143de5dd7f61a980d0a2c3a42b6e1",
    "tmc_control_msgs/GripperApplyEffortGoal": "4240bdd401295cdf8950ba8eb51e7e93",
    "tmc_control_msgs/GripperApplyEffortResult": "82a32f60c101771ab80fefa76cf00cbc",
    "tmc_control_msgs/GripperApplyEffortFeedback": "82a32f60c101771ab80fefa76cf00cbc",
    # ours (the bridge's reset service): pinned so that a driver and a bridge of different checkouts still talk
    "bedtask_msgs/ResetWorld": "aaed765b2ec70e7520940b1833676ac3",
}

# In a subprocess: the generated classes' checksums, and genmsg's own compute_md5 over the .msg files that Debian's
# genaction.py writes from the same .action files (an independent route to the same numbers).
_MD5_PROBE = """
import importlib, json, sys
import genmsg.gentools, genmsg.msg_loader
types, gen_dir = json.loads(sys.argv[1]), sys.argv[2]
out = {"generated": {}, "genmsg": {}}
for t in types:
    pkg, name = t.split("/")
    module = importlib.import_module(f"{pkg}.{'srv' if pkg == 'bedtask_msgs' else 'msg'}")
    out["generated"][t] = getattr(module, name)._md5sum
search = {p: [f"/usr/share/{p}/msg"] for p in ("std_msgs", "actionlib_msgs", "trajectory_msgs", "geometry_msgs")}
search.update({p: [f"{gen_dir}/{p}", f"{sys.argv[3]}/{p}/msg"] for p in ("control_msgs", "tmc_control_msgs")})
for t in types:
    if not t.startswith("bedtask_msgs/"):
        ctx = genmsg.msg_loader.MsgContext.create_default()
        spec = genmsg.msg_loader.load_msg_by_type(ctx, t, search)
        genmsg.msg_loader.load_depends(ctx, spec, search)
        out["genmsg"][t] = genmsg.gentools.compute_md5(ctx, spec)
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def md5s(ros_env, ros_python, tmp_path_factory) -> dict:
    """{"generated": {type: md5}, "genmsg": {type: md5}} for every type of UPSTREAM_MD5."""
    if not GENACTION.exists():
        pytest.skip(f"{GENACTION} is missing (apt: libactionlib-msgs-dev): bash scripts/setup.sh --ros")
    gen_dir = tmp_path_factory.mktemp("genaction")
    for action in sorted(MSG_ROOT.glob("*/action/*.action")):
        out = gen_dir / action.parent.parent.name
        subprocess.run(["/usr/bin/python3", str(GENACTION), str(action), "-o", str(out)], check=True,
                       capture_output=True, timeout=60)
    done = ros_python([ "-c", "from bedtask_drivers.ros.rosenv import require_ros; require_ros()\n" + _MD5_PROBE,
                       json.dumps(sorted(UPSTREAM_MD5)), str(gen_dir), str(MSG_ROOT)], timeout=120)
    return {**json.loads(done.stdout.strip().splitlines()[-1]), "genaction_dir": gen_dir}


@pytest.mark.parametrize("type_name", sorted(UPSTREAM_MD5))
def test_generated_md5_equals_upstream(md5s, type_name):
    assert md5s["generated"][type_name] == UPSTREAM_MD5[type_name]


def test_genmsg_over_genaction_output_agrees(md5s):
    """Debian's genaction.py + genmsg's compute_md5 give the same checksums as the generated classes."""
    assert md5s["genmsg"] == {t: m for t, m in md5s["generated"].items() if not t.startswith("bedtask_msgs/")}


def test_action_expansion_is_genaction_verbatim(md5s):
    """bedtask_drivers.ros.genmsgs.action_to_msgs writes, byte for byte, the seven files genaction.py writes."""
    for action in sorted(MSG_ROOT.glob("*/action/*.action")):
        ours = action_to_msgs(action.stem, action.read_text())
        theirs = {f.stem: f.read_text() for f in (md5s["genaction_dir"] / action.parent.parent.name).glob(
            f"{action.stem}*.msg")}
        assert ours == theirs, action.name


def _tree(root: Path) -> dict[str, int]:
    return {str(f.relative_to(root)): f.stat().st_mtime_ns for f in sorted(root.rglob("*")) if f.is_file()}


def test_genmsgs_idempotent(ros_env, ros_python, tmp_path):
    out = tmp_path / "site"
    first = ros_python(["-m", "bedtask_drivers.ros.genmsgs", "--out", str(out)], timeout=120).stdout
    assert "generated in" in first
    tree = _tree(out)
    assert {f"{p}/{STAMP}" for p in PACKAGES} <= set(tree)
    assert "control_msgs/msg/_FollowJointTrajectoryActionGoal.py" in tree
    assert "bedtask_msgs/srv/_ResetWorld.py" in tree
    again = ros_python(["-m", "bedtask_drivers.ros.genmsgs", "--out", str(out)], timeout=120).stdout
    assert "up to date" in again
    assert _tree(out) == tree  # nothing rewritten
    # a stale stamp (definitions changed) regenerates
    (out / "tmc_control_msgs" / STAMP).write_text("stale\n")
    assert "generated in" in ros_python(["-m", "bedtask_drivers.ros.genmsgs", "--out", str(out)], timeout=120).stdout
    assert "up to date" in ros_python(["-m", "bedtask_drivers.ros.genmsgs", "--out", str(out)], timeout=120).stdout


def test_genmsgs_parallel_runs_generate_once(ros_env, tmp_path):
    """pytest-xdist workers calling require_ros() at once: one generates, the others wait and find it current."""
    cmd = [sys.executable, "-m", "bedtask_drivers.ros.genmsgs", "--out", str(tmp_path / "site")]
    procs = [subprocess.Popen(cmd, cwd=MSG_ROOT.parents[2], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True) for _ in range(4)]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, outs
    assert sum("generated in" in o for o in outs) == 1, outs


_PUB_SUB = """
import threading
import rospy
from bedtask_msgs.srv import ResetWorld, ResetWorldResponse
from control_msgs.msg import FollowJointTrajectoryActionGoal
from trajectory_msgs.msg import JointTrajectoryPoint

rospy.init_node("message_probe", anonymous=True, disable_signals=True)
got, box = threading.Event(), {}
rospy.Subscriber("/probe/follow_joint_trajectory/goal", FollowJointTrajectoryActionGoal,
                 lambda m: (box.setdefault("m", m), got.set()))
pub = rospy.Publisher("/probe/follow_joint_trajectory/goal", FollowJointTrajectoryActionGoal, queue_size=1, latch=True)
goal = FollowJointTrajectoryActionGoal()
goal.goal_id.id = "goal-1"
goal.goal.trajectory.joint_names = ["arm_lift_joint", "arm_flex_joint"]
goal.goal.trajectory.points = [JointTrajectoryPoint(positions=[0.25, -0.5], time_from_start=rospy.Duration(1.5))]
goal.goal.goal_time_tolerance = rospy.Duration(0.5)
pub.publish(goal)
assert got.wait(20), "no message came back through the master"
m = box["m"]
assert m.goal_id.id == "goal-1" and m.goal.trajectory.joint_names == ["arm_lift_joint", "arm_flex_joint"]
assert list(m.goal.trajectory.points[0].positions) == [0.25, -0.5]
assert m.goal.trajectory.points[0].time_from_start.to_sec() == 1.5 and m.goal.goal_time_tolerance.to_sec() == 0.5
rospy.Service("/probe/reset_world", ResetWorld, lambda req: ResetWorldResponse(True, f"{req.seed}:{req.side}"))
rospy.wait_for_service("/probe/reset_world", timeout=20)
reply = rospy.ServiceProxy("/probe/reset_world", ResetWorld)(seed=7, side="bottom")
assert reply.success and reply.message == "7:bottom", reply
print("OK", m._connection_header["md5sum"], m._connection_header["type"])
rospy.signal_shutdown("done")
"""


def test_message_and_service_through_roscore(roscore, ros_python):
    """A goal published and received, and a ResetWorld call answered, through the fixture's private roscore."""
    assert roscore.alive() and roscore["ROS_MASTER_URI"] == roscore.uri
    done = ros_python(_PUB_SUB, env=roscore, timeout=60)
    assert done.stdout.split()[-3:] == ["OK", UPSTREAM_MD5["control_msgs/FollowJointTrajectoryActionGoal"],
                                        "control_msgs/FollowJointTrajectoryActionGoal"]


def test_roscore_fixture_is_private_and_killable(roscore):
    port = roscore.port
    assert roscore.uri == f"http://127.0.0.1:{port}" and Path(roscore["ROS_LOG_DIR"]).parent.exists()
    roscore.kill()
    assert not roscore.alive()


_WITHOUT_ROS = """
import os, sys
import bedtask_drivers.ros.rosenv as rosenv
import bedtask_drivers.ros.systempath as systempath
assert "rospy" not in sys.modules, "importing rosenv imported rospy"
assert systempath.SYSTEM_DIST not in sys.path, "importing rosenv changed sys.path"
sys.path[:] = [p for p in sys.path if not os.path.isdir(os.path.join(p or ".", "rospy"))]
systempath.SYSTEM_DIST = "/nonexistent/dist-packages"  # as on a machine without Debian's ROS packages
from bedtask.errors import ConfigError
try:
    rosenv.require_ros("driver 'hsr'")
except ConfigError as exc:
    print(exc)
else:
    raise SystemExit("require_ros() raised nothing")
"""


def test_require_ros_without_ros_is_one_line(ros_python):
    done = ros_python(_WITHOUT_ROS, prelude=False, timeout=60)
    assert done.stdout.splitlines() == [
        "driver 'hsr' needs ROS 1 (rospy), which is not installed: bash scripts/setup.sh --ros"]
