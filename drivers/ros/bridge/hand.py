"""The simulated hand of ``bedtask ros-sim`` and the cloth it holds: closing pinches the cloth under the fingers as
the direct simulated robots do, the pinched cloth moves with the hand each physics step and slips past the
fingers' hold, released cloth settles.

:class:`SimHand` is a part of :class:`~bedtask_drivers.ros.bridge.node.SimBridge`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from bedtask.errors import GraspMissed

from .controllers import STEP, Trajectory

_TRACE = os.environ.get("BEDTASK_SIM_TRACE")


@dataclass
class Hand:
    """What the simulated hand holds."""

    held: list[int] = field(default_factory=list)
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    closed: bool = False
    held_time: float = 0.0
    slip_at: float | None = None
    settling: object = None
    #: the most pull (N) the squeeze of the gripper's command holds; None: the fingers' full grip
    hold_limit: float | None = None


class SimHand:
    """The hand and the cloth (a part of :class:`~bedtask_drivers.ros.bridge.node.SimBridge`)."""

    def _hand_trajectory_begins(self, mo: Trajectory) -> None:
        """The HSR's hand moved by its trajectory controller: opening lets go of the cloth the moment it starts,
        closing pinches as the grasp action does."""
        mo.began = True
        finger = self.iface.finger_joints[0]
        if finger not in mo.joints:
            return
        final = float(mo.points[-1][mo.joints.index(finger)])
        if final > self.iface.finger_holding + 0.1:
            self._let_go()
        elif not self.hand.closed:
            self._close_hand()

    def _gripper(self, server, key: str, closing: bool, hold_limit: float | None = None) -> None:
        """A gripper action's goal: close (pinching what lies between the fingers, holding a pull of at most
        ``hold_limit`` N) or open, then its result."""
        h = self.hand
        fingers = list(self.iface.finger_joints)
        if closing:
            self._close_hand()
            h.hold_limit = hold_limit
        else:
            self._let_go()
            for j in fingers:
                self.q[j] = self.iface.finger_open
        stalled = bool(h.held)
        if key == "grasp":
            res = self.m.GripperApplyEffortResult(effort=0.0, stalled=stalled)
        else:
            pos = sum(self.q[j] for j in fingers)
            res = self.m.GripperCommandResult(position=pos, effort=0.0, stalled=stalled,
                                              reached_goal=not stalled)
        self._publish_state(force=True)
        server.set_succeeded(res)

    def _close_hand(self) -> None:
        """Close the fingers at the tool point: the cloth under them is pinched (or the grasp misses)."""
        h, w = self.hand, self.world
        # the dice of one grasp, drawn as the simulated robots draw them (grasp time, then the pull's seed)
        self.sim.spec.grasp_time.sample(self.sim._rng)
        pull_rng = np.random.default_rng(self.sim._rng.integers(2**63))
        u_miss, u_slip, u_slip_at = pull_rng.random(3)
        tool = self.tool_in_bed()
        try:
            verts, _ = w._close_fingers(tool, u_miss)
        except GraspMissed:
            verts = []
        g = w.grasp
        self.rospy.loginfo(f"bedtask_sim: the hand closed ({'on cloth' if verts else 'on nothing'})")
        if self.fault_pending in ("arm_abort", "arm_silent"):
            self.fault, self.fault_pending = self.fault_pending, "none"
        elif self.fault_pending != "none":
            self.fault_pending += "@look"  # when the next head goal ends
        h.closed, h.held, h.held_time = True, verts, 0.0
        h.slip_at = u_slip_at if (g.enabled and u_slip < g.slip_prob) else None
        if verts:
            h.offset = w.data.mocap_pos[w.gripper_mocap] - tool
        for j in self.iface.finger_joints:
            self.q[j] = self.iface.finger_holding if verts else self.iface.finger_closed

    def _let_go(self) -> None:
        h, w = self.hand, self.world
        was_held = bool(h.held)
        w._release_all()
        h.held, h.closed, h.slip_at = [], False, None
        if was_held:
            w.data.mocap_pos[w.gripper_mocap] = w.data.mocap_pos[w.gripper_mocap] + [0, 0, 0.15]
            h.settling = w._settle_steps()

    def _hand_step(self) -> None:
        """Carry the pinched cloth with the hand for one physics step; it slips past the fingers' hold."""
        h, w = self.hand, self.world
        if not h.held:
            self._settle_step()
            return
        w.data.mocap_pos[w.gripper_mocap] = self.tool_in_bed() + h.offset
        w._step()
        if _TRACE:
            with open(_TRACE, "a") as f:
                f.write(f"{self.clock:.3f} {' '.join(f'{v:.4f}' for v in w.data.mocap_pos[w.gripper_mocap])} "
                        f"{w._pinch_force():.2f}\n")
        h.held_time += STEP
        force = w._pinch_force()
        msg = self.m.WrenchStamped()
        msg.header.stamp = self.rospy.Time.from_sec(self.clock)
        msg.header.frame_id = self.facts.tool_frame
        msg.wrench.force.z = force
        self.pub_wrench.publish(msg)
        g = w.grasp
        arm = next((mo for mo in self.motions if getattr(mo, "kind", "") == "arm"), None)
        slip_at = None if h.slip_at is None or arm is None else h.slip_at * float(arm.times[-1])
        hold = g.max_hold_force if h.hold_limit is None else min(g.max_hold_force, h.hold_limit)
        if g.enabled and (force > hold or (slip_at is not None and h.held_time >= slip_at)):
            why = f"{force:.1f} N > {hold:g} N" if force > hold else "the slip die"
            self.rospy.loginfo(f"bedtask_sim: the cloth slipped out of the hand after {h.held_time:.2f} s ({why})")
            self._let_go()
            h.closed = True
            for j in self.iface.finger_joints:
                self.q[j] = self.iface.finger_closed
            self._publish_state(force=True)

    def _settle_step(self) -> None:
        h, w = self.hand, self.world
        if h.settling is None:
            return
        try:
            next(h.settling)
        except StopIteration:
            h.settling = None
            w.data.mocap_pos[w.gripper_mocap] = w.park
            from bedtask_drivers.sim.mujoco_gl import mujoco

            mujoco.mj_kinematics(w.model, w.data)
