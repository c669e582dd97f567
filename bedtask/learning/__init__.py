"""Learning the pick point (paper Section 4): data, preprocessing, networks, training and evaluation.

==============  ==========================================================================
module          what it holds
==============  ==========================================================================
labels          the red-mark labeller: pick-point labels from the RGB image
dataset         the dataset folder: PNG images, an append-only fsynced manifest table
collect         ``bedtask collect``: the paper's protocol on the simulated HSR and Fetch
preprocess      Section 4.1: depth cut-off, scaling, triplication, resizing; 10x augmentation
nets            the frozen pre-trained extractor, the head, the grasp and success networks
pretrain        the synthetic pre-training that made the shipped extractor
model           checkpoints (self-contained) and the loaded model the task uses
train           ``bedtask train``: features once per augmented image, grouped CV, final fit
evaluate        ``bedtask evaluate``: held-out error, Harris, success accuracy, ablations, plots
==============  ==========================================================================

Nothing here is imported by ``import bedtask``; torch is needed only by nets,
model, train and evaluate.
"""
