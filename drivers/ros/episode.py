"""A rollout's reset in the ``hsr`` and ``fetch`` drivers, and the operator beside the robot.

The bed is reset through the reset service where the robot side offers one (``bedtask ros-sim`` does), else by
the operator, asked on the terminal and confirmed with Enter or a message on ``operator_ready``.
:class:`Episode` is a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`.
"""

from __future__ import annotations

import select
import sys
import threading
import time

from bedtask.errors import DriverFault, DriverTimeout
from bedtask.types import Side


class Episode:
    """Resets and the operator (a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`)."""

    def reset(self, seed: int | None = None, side: Side = Side.BOTTOM) -> None:
        """Reset the bed: through the reset service where the robot side offers one (the simulator does), else
        by the operator (a prompt on the terminal, or a message on ``operator_ready``); then move to ``side``."""
        side = Side.parse(side)
        self.t.check_master()
        self._cancel_goals()
        self._side = None
        service = self.reset_service
        if service:
            self._reset_service(service, seed, side)
        else:
            self._reset_operator(seed, side)
        self._mark_state()
        if self._dry is not None:  # the virtual state starts where the robot really is
            self._dry.begin_rollout(seed)
        from bedtask.manipulator import wait

        if service:
            # the reset put the robot at the side: take up the posture that looks at the bed
            wait(self._timed("look", self._posture(side)))
        else:
            wait(self.start_move_to_side(side))
        self._robot_time = 0.0

    def _reset_service(self, name: str, seed: int | None, side: Side) -> None:
        proxy = self.t.service(name, self._msgs.ResetWorld, self.iface.timeouts.connect)
        box: dict = {}

        def call():
            try:
                box["response"] = proxy(seed=-1 if seed is None else int(seed), side=side.value)
            except Exception as exc:  # noqa: BLE001
                box["error"] = exc

        th = threading.Thread(target=call, daemon=True)
        th.start()
        th.join(self.iface.timeouts.connect + 120.0)
        if th.is_alive():
            raise DriverTimeout(f"reset service {name}: no answer")
        if "error" in box:
            raise DriverFault(f"reset service {name} failed: {box['error']}")
        if not box["response"].success:
            raise DriverFault(f"reset service {name}: {box['response'].message}")

    def _reset_operator(self, seed: int | None, side: Side) -> None:
        self._await_operator(f"reset (seed {seed}): spread the blanket, put the robot near the {side.value} side",
                             "the reset")

    def wait_for_operator(self, prompt: str) -> None:
        """Ask the operator to do ``prompt`` (on stderr) and wait for Enter on a terminal or a message on
        ``operator_ready`` (:meth:`~bedtask.manipulator.Manipulator.wait_for_operator`); the next ``observe`` takes
        a frame newer than the confirmation."""
        self.t.check_master()
        self._await_operator(prompt, "it")
        self._settled = self._now()

    def _await_operator(self, prompt: str, what: str) -> None:
        """Print ``prompt`` with how to confirm it, and wait for the confirmation: Enter on a terminal, or a
        std_msgs/Empty on ``operator_ready`` that arrives after the prompt; within ``timeouts.operator``."""
        topic = self.iface.operator_ready
        cache = self.t.latest(topic, self._msgs.Empty, keep=1) if topic else None
        since = time.time()
        # only a confirmation that arrives after this prompt counts: the arrivals are counted (the cache keeps
        # one message, so its length stops growing after the first), and an earlier one is the last prompt's
        seen = cache.count if cache else 0
        print(f"[{self.robot}] {prompt}, then press Enter" + (f" or publish to {topic}" if topic else ""),
              file=sys.stderr, flush=True)
        deadline = since + self.iface.timeouts.operator
        interactive = sys.stdin is not None and sys.stdin.isatty()
        while time.time() < deadline:
            if cache is not None and cache.count > seen:
                return
            if interactive and select.select([sys.stdin], [], [], 0.1)[0]:
                sys.stdin.readline()
                return
            time.sleep(0.05)
            self.t.check_master()
        raise DriverTimeout(f"the operator did not confirm {what} within {self.iface.timeouts.operator:.0f} s")
