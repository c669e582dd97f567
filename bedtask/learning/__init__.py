"""Learning the pick point (paper Section 4): data, preprocessing, networks, training and evaluation.

==============  ==========================================================================
module          what it holds
==============  ==========================================================================
labels          the red-mark labeller: pick-point labels from the RGB image
dataset         the dataset folder: PNG images and the manifest table, read
dataset_writer  writing one: append-only, fsynced, one writer at a time
verify          ``bedtask verify``: a dataset folder checked whole
collect         ``bedtask collect`` (a package): the paper's protocol on the simulated HSR and Fetch
robot_collect   ``bedtask collect --driver hsr|fetch``: the protocol on a real robot, with an operator
bags            ``bedtask import-bag`` (a package): frames from ROS 1 / ROS 2 bags and MCAP files
preprocess      Section 4.1: depth cut-off, scaling, triplication, resizing; 10x augmentation
extractor       the frozen pre-trained feature extractor, its spec and its files
heads           the heads on its features: the paper's, and the heatmap head
nets            the grasp and success networks (extractor + head); pick-point targets
weights         one line saying why a torch weights file would not load
scenes          the synthetic depth scenes the shipped extractor was pre-trained on
pretrain        the synthetic pre-training that made the shipped extractor
model           checkpoints (self-contained) and the loaded model the task uses
train           ``bedtask train``: features once per augmented image, grouped CV, final fit
evaluate        ``bedtask evaluate``: held-out error, Harris, success accuracy
ablations       the evaluation's ablations: data size, a frozen against a fine-tuned extractor
evalplots       the evaluation's plots
==============  ==========================================================================

Nothing here is imported by ``import bedtask``; torch is needed only by the extractor, heads, nets,
scenes, pretrain, model, train and evaluate.
"""
