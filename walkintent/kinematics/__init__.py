"""Leg kinematics: what a walker can measure of the legs from depth, and the same from the truth.

The synthetic generator's per-frame ground truth (``truth/kinematics.npz`` in a trial folder:
never a model input) is written and read by :mod:`walkintent.synthetic.truth`, below this
package, since the generator writes it.  :mod:`walkintent.kinematics.features`
names one per-tick feature layout (:data:`~walkintent.kinematics.features.LEG_FEATURES`);
:mod:`walkintent.kinematics.streams` produces it at the model rate from either source: the
truth, or the depth frames and depth leg masks (:mod:`walkintent.kinematics.depth`, cached by
:mod:`walkintent.kinematics.cache`).
"""
