"""One ``fit`` at a time in a run folder: an ``fcntl.flock`` on ``run.lock``, held open.

The lock is taken before anything looks at the folder's contents and held until the fit has
written its last file, so a second ``fit`` into the same folder — started at any moment, with
or without ``--resume`` or ``--force`` — is refused with one line naming the holder's pid.

``flock`` belongs to the open file: the kernel releases it when the holder exits, however it
dies (kill -9 included), so a lock never goes stale. A fit that ends normally (or by an error or
a signal it handles) removes ``run.lock``; a ``run.lock`` found with the pid of a process that
is gone therefore means that process was killed, which the next fit says in a
:class:`StaleLockWarning` before it takes the folder over.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from walkintent.errors import OutputExistsError

__all__ = ["LOCK_NAME", "RunLockedError", "StaleLockWarning", "hold_run_lock", "is_rank_zero"]

LOCK_NAME = "run.lock"


class RunLockedError(OutputExistsError):
    """Another process holds the run folder's lock."""


class StaleLockWarning(UserWarning):
    """A lock file of a process that is gone was found (and taken over)."""


def _holder(fd: int) -> dict[str, Any]:
    """What the lock file says about its writer (empty when it says nothing readable)."""
    try:
        raw = os.pread(fd, 4096, 0)
        data = json.loads(raw.decode("utf-8")) if raw.strip() else {}
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (one owned by another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _describe(holder: dict[str, Any], *, since: bool = True) -> str:
    pid = holder.get("pid")
    if not pid:
        return "another process"
    host = holder.get("host")
    where = f" on {host}" if host and host != socket.gethostname() else ""
    started = f", since {holder['started']}" if since and holder.get("started") else ""
    return f"pid {pid}{where}{started}"


def _open_locked(path: Path) -> int:
    """Open ``path`` and take its exclusive lock; the file descriptor, or RunLockedError."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise RunLockedError(
                f"{path.parent}: another walkintent fit ({_describe(holder)}) is writing into "
                "this run folder; wait for it to end or choose another --out"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        # The holder removes the file as it ends: a lock on a file no longer at ``path`` locks
        # nothing that a newcomer would see. Open the file at ``path`` again.
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


#: Environment variables by which launchers (Lightning's DDP script launcher, torchrun, Slurm)
#: give each process of one distributed fit its rank.
RANK_VARIABLES = ("RANK", "LOCAL_RANK", "NODE_RANK", "SLURM_PROCID")


def is_rank_zero() -> bool:
    """Whether this process is the first of its distributed fit (or not distributed at all):
    the other ranks run the same command into the same folder and must not be refused."""
    for name in RANK_VARIABLES:
        value = os.environ.get(name, "0").strip() or "0"
        if value.isdigit() and int(value) != 0:
            return False
    return True


@contextmanager
def hold_run_lock(folder: str | Path) -> Iterator[Path]:
    """Hold ``folder``'s lock for the block (creating the folder); yields the lock file's path.

    Refuses with :class:`RunLockedError` when another process holds it; warns
    (:class:`StaleLockWarning`) when the lock file names a process that is gone. A process of
    a distributed fit other than rank 0 (:func:`is_rank_zero`) takes no lock: rank 0 holds it
    for them all.
    """
    import warnings

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    if not is_rank_zero():
        yield path
        return
    fd = _open_locked(path)
    try:
        before = _holder(fd)
        pid = int(before.get("pid") or 0)
        same_host = before.get("host") in (None, socket.gethostname())
        if pid and pid != os.getpid() and not (same_host and pid_alive(pid)):
            warnings.warn(
                f"{path}: taking over the lock of {_describe(before, since=False)}, which is no "
                "longer running (it was killed before it could remove the lock)",
                StaleLockWarning,
                stacklevel=3,
            )
        mine = {"pid": os.getpid(), "host": socket.gethostname(), "started": _now()}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(mine) + "\n").encode("utf-8"), 0)
        os.fsync(fd)
        yield path
    finally:
        try:
            with suppress(OSError):  # an error here must not hide the one that ends the run
                path.unlink(missing_ok=True)  # still holding the lock: no one else is inside
        finally:
            os.close(fd)


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")
