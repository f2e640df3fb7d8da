"""The embedded default dataset: synthetic recordings generated on first use, then reused.

Every command that takes an optional ``DATA_DIR`` falls back to this, so a first run needs no
download. The folder name carries the generator's settings and version, so a new generator
never serves an old dataset, and a generation interrupted half-way is never mistaken for a
finished one (it is built under a temporary name and renamed when complete).

The generator itself lives above this package (:mod:`walkintent.synthetic` writes datasets
with :mod:`walkintent.data.writer`), so it is passed in: as ``generate=``, or registered once
with :func:`register_default_generator`, which importing :mod:`walkintent.synthetic` does (the
CLI imports it).  A default dataset generated earlier is reused without any generator.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from walkintent.errors import ConfigError

#: Bump when the generator's output changes, so cached default datasets are regenerated.
GENERATOR_VERSION = 1


@dataclass(frozen=True)
class SynthSettings:
    participants: int = 15
    trials_per_circuit: int = 2
    size: int = 160
    seed: int = 0

    def folder_name(self) -> str:
        return (
            f"synthetic-v{GENERATOR_VERSION}-p{self.participants}-t{self.trials_per_circuit}"
            f"-{self.size}px-seed{self.seed}"
        )


DEFAULT_SETTINGS = SynthSettings()


class DatasetGenerator(Protocol):
    """What generates the default dataset (``walkintent.synthetic.generator.generate_dataset``)."""

    def __call__(
        self,
        out_dir: Path,
        *,
        participants: int,
        trials_per_circuit: int,
        size: int,
        seed: int,
        workers: int,
        progress: bool,
    ) -> object: ...


_registered: DatasetGenerator | None = None


def register_default_generator(generate: DatasetGenerator | None) -> None:
    """Use ``generate`` when the default dataset must be generated and no ``generate=`` is
    given (None unregisters)."""
    global _registered
    _registered = generate


def registered_generator() -> DatasetGenerator | None:
    return _registered


def cache_home() -> Path:
    """Root of walkintent's caches: ``$WALKINTENT_HOME``, else ``$XDG_CACHE_HOME/walkintent``."""
    explicit = os.environ.get("WALKINTENT_HOME")
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "walkintent"


def default_dataset_dir(
    settings: SynthSettings = DEFAULT_SETTINGS,
    *,
    generate: DatasetGenerator | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> Path:
    """Path of the default synthetic dataset, generating it first (with ``generate``, else the
    registered generator) if it is not there yet."""
    home = cache_home()
    final = home / settings.folder_name()
    if (final / "dataset.json").is_file():
        return final
    generate_dataset = generate or _registered
    if generate_dataset is None:
        raise ConfigError(
            f"no dataset folder given and the default dataset ({final}) is not generated yet, "
            "and no generator is registered: pass a dataset folder, or import "
            "walkintent.synthetic first (it registers the generator)"
        )
    home.mkdir(parents=True, exist_ok=True)
    # One process generates; others wait for it and then reuse its result.
    with open(home / f".{settings.folder_name()}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if (final / "dataset.json").is_file():
            return final
        building = home / f".{settings.folder_name()}.building"
        shutil.rmtree(building, ignore_errors=True)
        generate_dataset(
            building,
            participants=settings.participants,
            trials_per_circuit=settings.trials_per_circuit,
            size=settings.size,
            seed=settings.seed,
            workers=workers or min(2, os.cpu_count() or 1),
            progress=progress,
        )
        os.replace(building, final)
    return final
