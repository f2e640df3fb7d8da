"""Leg kinematics: the generator's ground truth and what a walker can measure from depth.

:mod:`walkintent.kinematics.truth` writes and reads the synthetic generator's per-frame ground
truth (``truth/kinematics.npz`` in a trial folder: never a model input), and replays it from a
dataset's seed for datasets made before it existed.  :mod:`walkintent.kinematics.features`
names one per-tick feature layout (:data:`~walkintent.kinematics.features.LEG_FEATURES`) and
produces it at the model rate from either source: the truth, or the depth frames and depth leg
masks (:mod:`walkintent.kinematics.depth`).
"""
