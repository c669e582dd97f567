"""Learning the pick point (paper Section 4): preprocessing, augmentation; networks and training to come.

Only :mod:`bedtask.learning.preprocess` exists so far (issue 5 is open).
"""
