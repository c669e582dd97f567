"""``bedtask import-bag``: a pick-point dataset from a real robot's camera recordings.

Reads ROS 1 bags (``rosbag record``), ROS 2 bags (``ros2 bag record``, sqlite3 or mcap storage: the bag's
folder) and MCAP files with :mod:`rosbags` (its ``AnyReader`` and type stores: no ROS installation needed).
From the head camera's three topics (:data:`ROBOT_TOPICS`, or the ones given):

1. every **depth** frame is paired with the **RGB** frame nearest to it in header stamp, if that is within
   ``max_dt`` seconds (the robot drivers pair frames the same way); a depth frame without one is *unpaired*:
   it is reported (in the summary and ``meta.json``), not written;
2. the images are converted as the robot drivers read them: ``rgb8``/``bgr8`` to RGB, ``16UC1`` (mm) and
   ``32FC1`` (m) to metres; any other encoding is one error line naming the topic and the encoding;
3. the intrinsics come from the ``camera_info`` message nearest in stamp;
4. the frame is labelled from the red mark by the labeller ``bedtask collect`` and ``bedtask relabel`` use
   (:func:`bedtask.learning.labels.label_from_rgb`); a frame where the mark is not found, or only specks or
   marks off the robot's half are, is kept unlabelled with the reason.

The labeller places the mark on the bed, so it needs the head camera's pose in the bed frame, which comes
from the recording as a real robot's does (:class:`TfTree`): the bag's ``/tf`` and ``/tf_static`` make the
transform tree, and the pose of the colour image's ``header.frame_id`` in the fixed frame (``map``, or
``odom`` when the bag has no map frame; ``fixed_frame`` to choose) at the image's stamp, interpolated between
tf messages, is taken relative to the bed, whose pose in the fixed frame is ``bed_pose`` (``[x, y, yaw]``:
the floor point under the bed's centre and the yaw of its long axis, as the ROS drivers' ``bed_pose``).  A
frame with no tf within ``tf_tolerance`` seconds of its stamp on some link of the chain is kept unlabelled,
without a pose, with the reason.  ``camera`` (eye and look-at point in the bed frame, ``--camera-pose``)
overrides the tf for every frame; a bag with neither is refused in one line.

Each bag is one **rollout** (record one bag per toss and its pulls, as the paper's protocol does), so that
training holds out and cross-validates whole recordings; its frames are its pulls, in stamp order.  The
dataset is written as ``bedtask collect`` writes one (:mod:`bedtask.learning.dataset`: images renamed into
place before their manifest row, the folder locked, ``meta.json`` and ``labels.json`` replaced atomically),
so ``bedtask verify``, ``train``, ``finetune``, ``evaluate`` and ``relabel`` take it.  The frames have no
simulator truth: the ``true_*``, seed and coverage columns (``side_coverage``, ``coverage``,
``coverage_threshold``, ``covered``) are empty and ``meta.json`` says ``"truth": false`` -- the success
network does not train on such frames.

========  ==========================================================================================
module    what it holds
========  ==========================================================================================
images    ROS image and camera_info messages as arrays and intrinsics (the ROS drivers' decoder too)
tf        the recording's transform tree: the camera's pose at an image's stamp
importer  :func:`import_bags`: pairing, decoding, placing and labelling the frames into a dataset
========  ==========================================================================================
"""

from .images import IMAGE_ENCODINGS, decode_image, intrinsics_from_info
from .importer import BLANKET, ROBOT_TOPICS, TF_TOPICS, ImportConfig, import_bags
from .tf import TfTree

__all__ = ["BLANKET", "IMAGE_ENCODINGS", "ROBOT_TOPICS", "TF_TOPICS", "ImportConfig", "TfTree", "decode_image",
           "import_bags", "intrinsics_from_info"]
