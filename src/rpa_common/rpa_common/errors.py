"""The one base class for errors a user can cause (bad file, bad parameter, bad input), and the one
bounded reader of files a user names."""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path


class UserError(Exception):
    """An error caused by the user's input; shown as one line, never as a traceback."""


class GeometryError(UserError, ValueError):
    """A rotation, quaternion or pose that is not one (wrong shape, NaN, zero quaternion, not orthonormal)."""


MAX_USER_FILE_BYTES = 1 << 20  # 1 MiB: far above any camera_info, camera database, key or config file

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def read_user_bytes(path: str | Path, what: str, error: type[UserError] = UserError,
                    max_bytes: int = MAX_USER_FILE_BYTES) -> bytes:
    """The bytes of a regular file the user named, at most ``max_bytes`` of them.

    Everything else is ``error`` with one line naming ``what`` and the path: missing, unreadable,
    a directory, a FIFO, a device (``/dev/zero``, ``/dev/urandom``) or a socket, and a file over
    the limit. The file is opened non-blocking (a FIFO with no writer never hangs), checked with
    ``fstat`` on the open descriptor (no race with a rename), and read up to one byte past the
    limit, so a file that grows while it is read is refused too; memory never exceeds the limit.
    """
    p = Path(path).expanduser()
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise error(f"{what} not found: {path}") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    try:
        mode = os.fstat(fd).st_mode
        for test, kind in _KINDS:
            if test(mode):
                raise error(f"cannot read {what} {path}: it is {kind}, not a regular file")
        size = os.fstat(fd).st_size
        if size > max_bytes:
            raise error(f"{what} {path} is {size} bytes, over the {_size(max_bytes)} limit: not a {what}")
        chunks, total = [], 0
        while total <= max_bytes:
            try:
                chunk = os.read(fd, max_bytes + 1 - total)
            except OSError as exc:
                if exc.errno == errno.EAGAIN:
                    continue
                raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > max_bytes:
            raise error(f"{what} {path} grew past the {_size(max_bytes)} limit while read: not a {what}")
        return b"".join(chunks)
    finally:
        os.close(fd)


def read_user_file(path: str | Path, what: str, error: type[UserError] = UserError,
                   max_bytes: int = MAX_USER_FILE_BYTES) -> str:
    """The UTF-8 text of a file the user named (:func:`read_user_bytes`'s checks and limit). Missing,
    unreadable, not a regular file, too big or not text: ``error`` with one line naming ``what``
    (e.g. "camera_info file not found: x.yaml", "cannot read ... : Permission denied")."""
    data = read_user_bytes(path, what, error, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"cannot read {what} {path}: not UTF-8 text (byte {exc.start})") from None


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 and n % (1 << 20) == 0 else f"{n} bytes"
