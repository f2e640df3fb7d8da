"""The importers' errors: one line naming the map key, or the bag (and topic) at fault."""

from __future__ import annotations

from pathlib import Path

from walkintent.errors import ConfigError, WalkIntentError


class MapError(ConfigError):
    """A mapping file is not valid: ``MAP.yaml: key: problem``."""

    def __init__(self, path: str | Path, key: str, problem: str) -> None:
        # ``path`` may be a label ("the shipped map realsense_ros"), named as it is
        self.path, self.key, self.problem = path, key, problem
        where = f"{self.path}: {key}" if key else str(self.path)
        super().__init__(f"{where}: {problem}")


class SourceError(WalkIntentError):
    """A recording (bag, video) cannot be imported: ``SRC: topic T: problem``."""

    def __init__(self, source: str | Path, problem: str, topic: str | None = None) -> None:
        self.source, self.topic, self.problem = Path(source), topic, problem
        where = f"{self.source}: topic {topic}" if topic else str(self.source)
        super().__init__(f"{where}: {problem}")
