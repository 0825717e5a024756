"""The one base class for errors a user can cause (bad file, bad parameter, bad input)."""

from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input; shown as one line, never as a traceback."""


class GeometryError(UserError, ValueError):
    """A rotation, quaternion or pose that is not one (wrong shape, NaN, zero quaternion, not orthonormal)."""
