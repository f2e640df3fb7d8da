"""The embedded default dataset: synthetic recordings generated on first use, then reused.

Every command that takes an optional ``DATA_DIR`` falls back to this, so a first run needs no
download. The folder name carries the generator's settings and version, so a new generator
never serves an old dataset, and a generation interrupted half-way is never mistaken for a
finished one (it is built under a temporary name and renamed when complete).
"""

from __future__ import annotations

import fcntl
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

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
    workers: int | None = None,
    progress: bool = True,
) -> Path:
    """Path of the default synthetic dataset, generating it first if it is not there yet."""
    from walkintent.synthetic.generator import generate_dataset

    home = cache_home()
    home.mkdir(parents=True, exist_ok=True)
    final = home / settings.folder_name()
    if (final / "dataset.json").is_file():
        return final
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
