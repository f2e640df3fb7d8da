"""Write files so that a reader never sees half of one: write a temporary name, then rename.

The temporary file lies in the final file's folder (``os.replace`` is atomic only within one
file system: a temp file in ``$TMPDIR`` would be *copied* into the final name, which a kill or a
full disk can leave truncated), is flushed to disk (``fsync``) before the rename, and the folder
is synced after it, so an interrupted run — or a power cut — leaves either the old file or the
new one, never a truncated mix.

Every temporary name starts with a dot and holds ``.tmp``: ``.last.ckpt.<random>.tmp``, or,
where the real suffix must stay last, ``.model.<random>.tmp.ts``.  A killed process cannot
remove its temp file; :func:`remove_stale_temps` does, the next time the folder is opened.

An ``OSError`` of the write itself (a full disk, a read-only folder) is raised naming the final
path, not the temporary one: that is the file the user asked for.
"""

from __future__ import annotations

import errno
import json
import os
import re
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: ``.<final name>.<8 random characters of mkstemp>.tmp[.<suffix>]``
_TEMP_NAME = re.compile(r"^\.(?P<final>.+)\.[a-z0-9_]{8}\.tmp(?P<suffix>\.[A-Za-z0-9]+)?$")


def temp_beside(path: Path, *, keep_suffix: bool = False) -> Path:
    """Create an empty temporary file in ``path``'s folder and return its path.

    ``keep_suffix`` keeps ``path``'s suffix last (``.model.<random>.tmp.ts``), for writers that
    look at it (``torch.export.save`` warns about names not ending in ``.pt2``).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    if keep_suffix and path.suffix:
        prefix, suffix = f".{path.stem}.", f".tmp{path.suffix}"
    else:
        prefix, suffix = f".{path.name}.", ".tmp"
    try:
        handle, name = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=path.parent)
    except OSError as exc:
        raise _naming(exc, path, None) from exc
    os.close(handle)
    return Path(name)


def is_temp_name(name: str) -> bool:
    """Whether ``name`` is one of this module's temporary names."""
    return _TEMP_NAME.match(name) is not None


def _temp_final_name(name: str) -> str | None:
    """The final file name a temporary name stands for (``None`` if it is not one)."""
    match = _TEMP_NAME.match(name)
    if match is None:
        return None
    return match["final"] + (match["suffix"] or "")


def remove_stale_temps(
    folder: Path, *, recursive: bool = True, finals: Iterable[str] | None = None
) -> list[Path]:
    """Remove the temporary files a killed writer left in ``folder``; returns those removed.

    ``finals`` limits the clean-up to the temporary files of these final names (e.g. only the
    exports' ``model.ts``, ``model.pt2``, ...). Call it only where no other process is writing
    into ``folder``: a live writer's temporary file looks the same as a dead one's.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    wanted = None if finals is None else set(finals)
    candidates = folder.rglob(".*") if recursive else folder.glob(".*")
    removed: list[Path] = []
    for path in candidates:
        final = _temp_final_name(path.name)
        if final is None or (wanted is not None and final not in wanted):
            continue
        if path.is_file() and not path.is_symlink():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def fsync_file(path: Path) -> None:
    """Flush ``path``'s data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort where the file system cannot)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return  # e.g. Windows cannot open a folder
    try:
        os.fsync(fd)
    except OSError as exc:  # pragma: no cover - file systems without directory fsync
        if exc.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(fd)


def _naming(exc: OSError, path: Path, tmp: Path | None) -> OSError:
    """``exc`` about ``path`` when it names the temporary file (or no file), else ``exc``.

    ``tmp`` None: the temporary file could not be created (its name is then a random one in
    ``path``'s folder).
    """
    name = exc.filename
    if name is None:
        about_temp = True
    elif tmp is not None:
        about_temp = Path(name) == tmp
    else:
        about_temp = Path(name).parent == path.parent
    if not about_temp:
        return exc  # about another file (e.g. one the body reads)
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


@contextmanager
def atomic_path(path: Path, *, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    The body writes the temporary file (and closes it); it is then synced to disk, renamed
    onto ``path`` and the folder synced. On any error the temporary file is removed.
    """
    tmp = temp_beside(path, keep_suffix=keep_suffix)
    try:
        yield tmp
        if tmp.is_file():
            os.chmod(tmp, 0o644)  # mkstemp creates 0600; a dataset is meant to be shared
            fsync_file(tmp)
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _naming(exc, path, tmp) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_all(handle: Any, data: bytes | memoryview) -> None:
    """Write every byte of ``data`` (tests replace this to simulate a full disk)."""
    handle.write(data)


def write_bytes(path: Path, data: bytes | memoryview) -> None:
    with atomic_path(path) as tmp, tmp.open("wb") as handle:
        _write_all(handle, data)
        handle.flush()


def write_text(path: Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def write_json(path: Path, data: Any) -> None:
    write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")
