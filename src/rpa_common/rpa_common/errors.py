"""The one base class for errors a user can cause (bad file, bad parameter, bad input)."""

from __future__ import annotations

from pathlib import Path


class UserError(Exception):
    """An error caused by the user's input; shown as one line, never as a traceback."""


class GeometryError(UserError, ValueError):
    """A rotation, quaternion or pose that is not one (wrong shape, NaN, zero quaternion, not orthonormal)."""


def read_user_file(path: str | Path, what: str, error: type[UserError] = UserError) -> str:
    """The text of a file the user named. Missing or unreadable: ``error`` with one line naming
    ``what`` (e.g. "camera_info file not found: x.yaml", "cannot read ... : Permission denied")."""
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        raise error(f"{what} not found: {path}") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
