"""On-disk cache of the depth leg kinematics of whole trials, beside the prepared frames.

Layout (under the frame cache's root, :func:`walkintent.data.cache.default_cache_dir`)::

    kin-<key>.npz    values float32 [T, F], valid bool [T, F], times_s, ticks, camera_frames
    kin-<key>.json   names, shape and the key's inputs (written last: the commit marker)

The key is the sha256 of the trial's ``fingerprint()``, the frame selection's parameters (target
rate and :func:`~walkintent.data.cache.selection_key`: the same inputs as the frame cache's
whole-trial key), the depth-mask and quality settings, the geometry settings and
:data:`KIN_CACHE_VERSION`, so a changed recording or setting never serves a stale entry.
Both files are written under a temporary name and renamed; an entry that cannot be read back,
or whose shapes disagree, is rebuilt.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from walkintent import atomic
from walkintent.data.cache import PrepParams, default_cache_dir, selection_key
from walkintent.data.format import TrialRecording
from walkintent.kinematics.depth import GeometryConfig, measure_depth_stream
from walkintent.kinematics.features import LEG_FEATURES, KinematicStream
from walkintent.masks.source import source_params

log = logging.getLogger(__name__)

KIN_CACHE_VERSION = 1
_ARRAYS = ("values", "valid", "times_s", "ticks", "camera_frames")


def kinematics_key(trial: TrialRecording, params: PrepParams) -> str:
    data: dict[str, Any] = {
        "kind": "depth-kinematics",
        "version": KIN_CACHE_VERSION,
        "fingerprint": trial.fingerprint(),
        "target_fps": params.target_fps,
        "masks": source_params(),
        "geometry": GeometryConfig().key(),
        "names": list(LEG_FEATURES),
    }
    data.update(selection_key(trial, params))  # the frame cache's: tolerance, timing rule
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _read(npz: Path, meta: Path) -> KinematicStream | None:
    try:
        data = json.loads(meta.read_text(encoding="utf-8"))
        if data.get("version") != KIN_CACHE_VERSION:
            return None
        names = tuple(str(n) for n in data["names"])
        with np.load(npz, allow_pickle=False) as archive:
            arrays = {k: archive[k] for k in _ARRAYS}
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, EOFError):
        return None
    n = len(arrays["times_s"])
    if arrays["values"].shape != (n, len(names)) or arrays["valid"].shape != (n, len(names)):
        log.warning("kinematics cache entry %s has the wrong shape; rebuilding", npz)
        return None
    return KinematicStream(
        names=names,
        times_s=arrays["times_s"],
        values=arrays["values"],
        valid=arrays["valid"],
        ticks=arrays["ticks"],
        camera_frames=arrays["camera_frames"],
        target_fps=float(data["target_fps"]),
    )


def _write(npz: Path, meta: Path, stream: KinematicStream, key: str) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **{k: getattr(stream, k) for k in _ARRAYS})
    atomic.write_bytes(npz, buffer.getvalue())
    atomic.write_json(
        meta,
        {
            "version": KIN_CACHE_VERSION,
            "key": key,
            "names": list(stream.names),
            "target_fps": stream.target_fps,
            "shape": list(stream.values.shape),
        },
    )


def has_cached_depth_stream(
    trial: TrialRecording, params: PrepParams | None = None, *, root: Path | str | None = None
) -> bool:
    """Whether the trial's depth stream is cached (its commit marker is written) at ``params``."""
    folder = Path(root) if root is not None else default_cache_dir()
    key = kinematics_key(trial, params or PrepParams())
    return (folder / f"kin-{key}.json").is_file() and (folder / f"kin-{key}.npz").is_file()


def cached_depth_stream(
    trial: TrialRecording,
    params: PrepParams | None = None,
    *,
    use_cache: bool = True,
    root: Path | str | None = None,
) -> KinematicStream:
    """The trial's depth kinematics from the cache, or measured now (and stored)."""
    params = params or PrepParams()
    if not use_cache:
        return measure_depth_stream(trial, params)
    folder = Path(root) if root is not None else default_cache_dir()
    key = kinematics_key(trial, params)
    npz, meta = folder / f"kin-{key}.npz", folder / f"kin-{key}.json"
    stream = _read(npz, meta)
    if stream is None:
        stream = measure_depth_stream(trial, params)
        folder.mkdir(parents=True, exist_ok=True)
        _write(npz, meta, stream, key)
    return stream
