"""How much of an ADD or DIF image is motion rather than static appearance (pure NumPy).

A window of ``k`` frames ``F_1 .. F_k`` is split into what a still camera and a still person
would give (every frame equal to the window's last frame ``F_k``, the image the camera shows at
the decision) and the rest, which only motion produces:

* ``add`` = ``sum_i F_i`` = ``k F_k`` (appearance) + ``sum_i (F_i - F_k)`` (motion);
* ``dif`` = ``F_k - F_1`` = ``0`` (appearance) + ``F_k - F_1`` (motion).

The **motion share** of a window is ``|motion|_1 / (|appearance|_1 + |motion|_1)``, summed over
pixels and channels in grey levels (before the [0, 1] mapping of :mod:`walkintent.data.inputs`);
a window in which nothing changed has share 0 (for DIF, 0 / 0 is read as 0).  DIF is motion by
construction (share 1 wherever anything changed); ADD is mostly appearance: a still image
weighted ``k`` times, plus a motion residue that is small when the person and the background
move little within 0.27 s.  ``motion_per_pixel`` is the mean ``|motion|`` per pixel and channel,
in grey levels of one frame (ADD's residue divided by ``k``), so the two forms compare.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from walkintent.data.inputs import check_form


def motion_parts(frames: np.ndarray, form: str) -> tuple[np.ndarray, np.ndarray]:
    """``(|appearance|_1, |motion|_1)`` per window of ``uint8 [..., k, H, W, C]`` (float64
    ``[...]``), in grey levels (see the module docstring)."""
    check_form(form)
    if frames.ndim < 4:
        raise ValueError(f"expected frames [..., k, H, W, C], got shape {frames.shape}")
    f = frames.astype(np.float32)
    last = f[..., -1, :, :, :]
    k = f.shape[-4]
    if form == "dif":
        motion = last - f[..., 0, :, :, :]
        appearance = np.zeros(motion.shape[:-3], dtype=np.float64)
    else:
        motion = f.sum(axis=-4) - k * last
        appearance = np.abs(k * last).sum(axis=(-3, -2, -1), dtype=np.float64)
    return appearance, np.abs(motion).sum(axis=(-3, -2, -1), dtype=np.float64)


def motion_share(frames: np.ndarray, form: str) -> np.ndarray:
    """The motion share in [0, 1] of each window ``uint8 [..., k, H, W, C]`` (0 when still)."""
    appearance, motion = motion_parts(frames, form)
    total = appearance + motion
    return np.divide(motion, total, out=np.zeros_like(total), where=total > 0)


def class_shares(
    windows: Iterable[tuple[np.ndarray, int]], form: str, class_names: tuple[str, ...]
) -> dict[str, dict[str, float]]:
    """Per class (and ``all``): the mean ``motion_share`` of its windows, the pooled share
    (sum of motion over the sum of both, over the class's windows), ``motion_per_pixel``
    and the number of windows, from ``(frames uint8 [k, H, W, C], label)`` pairs."""
    sums: dict[str, list[float]] = {name: [0.0, 0.0, 0.0, 0.0, 0.0] for name in class_names}
    sums["all"] = [0.0, 0.0, 0.0, 0.0, 0.0]  # share sum, appearance, motion, pixels, windows
    for frames, label in windows:
        appearance, motion = (float(v) for v in motion_parts(frames, form))
        total = appearance + motion
        share = motion / total if total > 0 else 0.0
        pixels = float(np.prod(frames.shape[-3:])) * (frames.shape[-4] if form == "add" else 1)
        for key in (class_names[int(label)], "all"):
            s = sums[key]
            s[0] += share
            s[1] += appearance
            s[2] += motion
            s[3] += pixels
            s[4] += 1
    out: dict[str, dict[str, float]] = {}
    for key, (share, appearance, motion, pixels, n) in sums.items():
        pooled = appearance + motion
        out[key] = {
            "motion_share": share / n if n else 0.0,
            "pooled_motion_share": motion / pooled if pooled > 0 else 0.0,
            "motion_per_pixel": motion / pixels if pixels else 0.0,
            "windows": int(n),
        }
    return out
