"""``bedtask collect --driver hsr`` end to end through a real roscore and ``bedtask ros-sim --robot hsr``.

The operator is a ROS node of its own (:data:`OPERATOR`): at each prompt ``collect`` prints on stderr the test
asks it to pull, and it makes the short pull through ros-sim's ``/bedtask_sim/operator_pull`` and confirms it on
``/bedtask/operator_ready``, as a person at the bed would press Enter.  It also listens to ``/bedtask_sim/mark``, the
simulator's true pixel of the red-marked corner in each head frame, keeping the last one of every state (reset
seed, operator pulls since): the frame recorded in that state, against which the dataset's labels are checked.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
from conftest import PRELUDE, REPO
from test_ros_drivers import BEDTASK, simulator

from bedtask.learning.dataset import Dataset

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900), pytest.mark.usefixtures("cores_to_ourselves")]

OPERATOR = """
import json, sys, threading
import rospy, std_msgs.msg as std
from bedtask_msgs.srv import ResetWorld
rospy.init_node("operator", anonymous=True, disable_signals=True)
marks, lock = {}, threading.Lock()

def on_mark(msg):
    m = json.loads(msg.data)
    with lock:
        marks[f"{m['seed']}/{m['operator_pulls']}"] = m

rospy.Subscriber("/bedtask_sim/mark", std.String, on_mark, queue_size=10)
ready = rospy.Publisher("/bedtask/operator_ready", std.Empty, queue_size=1)
rospy.wait_for_service("/bedtask_sim/operator_pull", 30)
pull = rospy.ServiceProxy("/bedtask_sim/operator_pull", ResetWorld)
print("ready", flush=True)
for line in sys.stdin:
    if line.strip() == "pull":
        r = pull(seed=-1, side="")
        ready.publish(std.Empty())
        print(("done " if r.success else "failed ") + r.message, flush=True)
    elif line.strip() == "marks":
        rospy.sleep(1.0)
        with lock:
            print(json.dumps(marks), flush=True)
        break
"""


@contextlib.contextmanager
def operator(env: dict):
    proc = subprocess.Popen([sys.executable, "-c", PRELUDE + OPERATOR], cwd=REPO, env=dict(env), text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        line = proc.stdout.readline().strip()
        assert line == "ready", line + proc.stderr.read()[-3000:]
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


def test_collect_on_the_simulated_hsr_with_an_operator_labels_as_the_simulator_marks_and_trains(roscore, tmp_path):
    data = tmp_path / "data"
    env = {**roscore, "MUJOCO_GL": "egl"}
    with simulator(roscore, "hsr"), operator(env) as op:
        cmd = [BEDTASK, "collect", "--driver", "hsr", "--out", str(data), "--per-robot", "9", "--pulls", "2",
               "--seed", "3"]
        col = subprocess.Popen(cmd, cwd=REPO, env=env, text=True, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, start_new_session=True)
        timer = threading.Timer(600, lambda: os.killpg(col.pid, signal.SIGKILL))
        timer.start()
        err, pulls = [], []
        try:
            for line in col.stderr:  # the operator answers each prompt
                err.append(line)
                if "publish to /bedtask/operator_ready" in line:
                    op.stdin.write("pull\n")
                    op.stdin.flush()
                    pulls.append(op.stdout.readline().strip())
            out = col.stdout.read()
            col.wait(30)
        finally:
            timer.cancel()
        log = "".join(err)[-4000:]
        assert col.returncode == 0, log
        op.stdin.write("marks\n")
        op.stdin.flush()
        marks = json.loads(op.stdout.readline())
    assert len(pulls) == 6 and all(p.startswith("done operator pull") for p in pulls), pulls
    assert "9 frames in" in out and "3 toss(es)" in out, out + log

    ds = Dataset.open(data)
    assert [s.id for s in ds] == [f"hsr-{seed:05d}_p{p:02d}" for seed in (3, 4, 5) for p in range(3)]
    errors = []
    for s in ds:
        mark = marks[f"{int(s.rollout.rsplit('-', 1)[1])}/{s.pull}"]
        assert s.row["true_u"] == "" and s.row["seed"] == ""  # a robot's frame: no simulator truth written
        if mark["visible"]:
            assert s.label is not None, (s.id, s.row["label_reason"], mark)
            errors.append(float(np.hypot(*(np.array(s.label) - mark["uv"]))))
        elif s.label is None:
            assert s.row["label_reason"], s.id
    assert len(errors) >= 6 and max(errors) < 15.0, errors

    done = subprocess.run([BEDTASK, "verify", str(data), "--deep"], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    import torch

    from bedtask.learning.extractor import ExtractorSpec, build_extractor, save_extractor

    torch.manual_seed(0)
    ext = save_extractor(build_extractor(ExtractorSpec(widths=(8, 8, 8), blocks=(1, 1, 1), strides=(2, 2, 1),
                                                       stem_width=8)), tmp_path / "ext.pt")
    train = subprocess.run(
        [BEDTASK, "train", "--data", str(data), "--robots", "hsr", "--kinds", "grasp", "--members", "1",
         "--folds", "2", "--lrs", "1e-3", "--regs", "0", "--cv-steps", "2", "--steps", "2", "--batch", "2",
         "--no-augment", "--threads", "1", "--holdout", "0.34", "--extractor", str(ext), "--out", str(tmp_path / "t")],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert train.returncode == 0, train.stdout[-3000:] + train.stderr[-3000:]
    assert (tmp_path / "t" / "grasp.pt").is_file()
