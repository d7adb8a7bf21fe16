"""One process per run folder: an advisory lock (`flock`) on `run.lock` inside the folder,
taken before anything else is written there and held until the process ends."""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

from qrl.errors import ConfigError

LOCK_NAME = "run.lock"


class RunLock:
    """The exclusive lock on one run folder (`with RunLock(out):` or `acquire`/`release`)."""

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / LOCK_NAME
        self.fd: int | None = None

    def acquire(self) -> RunLock:
        """Take the lock or raise one ConfigError line (held elsewhere, or a link)."""
        flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
        try:
            fd = os.open(self.path, flags, 0o644)
        except OSError as err:
            if err.errno == errno.ELOOP:
                raise ConfigError(f"{self.path} is a symbolic link; a run folder's files must "
                                  "be plain files (remove the link)") from None
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ConfigError(f"another process is running in {self.path.parent} (it holds "
                              f"{LOCK_NAME}); wait for it to end or stop it first") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def release(self) -> None:
        """Drop the lock (the file stays: removing it would race with a waiting process)."""
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
