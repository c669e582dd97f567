"""``bedtask collect``: the paper's data-collection protocol on the simulated HSR and Fetch.

For each rollout (seed ``S``, rollout id ``ROBOT-SSSSS``):

1. the robot is put at a long side (chosen from the seed) and the blanket is
   tossed, re-tossed until the nearest free corner is visible and within
   reach (the simulated driver's ``reset``, the authors' rule);
2. the head RGB-D frame is recorded (pull 0);
3. a scripted supervisor makes ``pulls`` short pulls: it grasps the true
   nearest free corner and pulls it a random fraction (``fraction``) of the
   way to just past the foot corner of its side, with a little sideways
   scatter; after each pull the head frame is recorded again.  A missed or
   slipped grasp is still followed by a frame (the blanket may have moved);
   an unreachable corner ends the rollout.

Each frame is labelled from its **RGB** image by the red mark
(:func:`bedtask.learning.labels.label_from_rgb`); the simulator's true
nearest corner is stored beside the label to measure the labeller, and the
near side's true coverage gives the success network's label.  Samples go to
a :mod:`bedtask.learning.dataset` folder, append-only.

Each rollout (one robot, one seed) is a task (:func:`collect_task`) on the project's Ray engine
(:class:`bedtask.run.parallel.Engine`: ``--workers N`` local worker processes, or a cluster with
``--ray-address``), or, with one worker, in this process.  A worker builds each robot's simulated driver at
its first rollout of the collection and keeps it; a task runs the rollout, writes its samples' images into
the dataset folder (durably, each renamed into place: the folder is all the nodes share) and returns the
rows.  The parent process alone owns the manifest: it takes the rollouts' rows in a fixed order, robot by
robot and each robot's seeds in order (round-robin over the robots still short of ``per_robot``, whatever
order the tasks finish in), appends those a robot still needs and shows the rate and ETA.  So the dataset
-- rows, their order and the image bytes -- is the same with any number of workers.  Tasks are submitted
a bounded window ahead (at most twice the workers per robot, and never more rollouts than could still be
needed: each gives at most ``pulls + 1`` samples), so every rollout started is one its robot needs; the
last one may make more samples than its robot still needs: their rows are dropped and their images
removed.  A worker that dies takes only its rollout with it: Ray runs it again (it writes the same
images again, byte for byte), and when the retries run out the collection stops with one line, the
manifest holding only whole samples.

Collection is resumable: run the same command again and it continues where it stopped -- rollouts are
deterministic in their seed, so a rollout cut short is replayed and only its missing samples are written.
A collection stopped or killed half-way can leave images without a row (a rollout being run): they are
harmless (:meth:`~bedtask.learning.dataset.Dataset.open` reads only the manifest's samples) and rewritten
with the same bytes when the collection continues.

=============  ======================================================================================
module         what it holds
=============  ======================================================================================
protocol       the protocol: its settings, a rollout's seed, side and id, the supervisor's short pulls
workers        the rollouts as tasks: each worker's robots, in this process or on Ray
collection     :func:`collect`: the manifest's rows in a fixed order, resumable
labelling      the labeller's report on a dataset, and ``bedtask relabel``
=============  ======================================================================================
"""

from .collection import collect
from .labelling import label_report, relabel
from .protocol import ROBOT_DRIVERS, CollectConfig, robot_reach, rollout_id, rollout_side, run_rollout, short_pull_goal
from .workers import Episode, collect_engine, collect_task, useful_workers

__all__ = ["ROBOT_DRIVERS", "CollectConfig", "Episode", "collect", "collect_engine", "collect_task", "label_report",
           "relabel", "robot_reach", "rollout_id", "rollout_side", "run_rollout", "short_pull_goal", "useful_workers"]
