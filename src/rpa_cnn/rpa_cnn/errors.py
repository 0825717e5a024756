"""The one error class for everything a user of rpa_cnn can get wrong.

A bad dataset (empty, one class, every file corrupt), a bad model or training config, a
missing or mismatched model file and a bad input image all raise :class:`CnnError`; CLIs
show it as one line and exit 2, services answer ``success=false`` with its message.
"""

from __future__ import annotations

from rpa_common.errors import UserError


class CnnError(UserError):
    """A user-caused problem in rpa_cnn (dataset, config, model file or input image).

    ``kind`` names the kind of problem where a caller counts them apart (cnn_node's diagnostics
    counters and throttle keys): e.g. ``model_missing``, ``model_metadata``, ``model_unreadable``,
    ``model_mismatch``; empty when nobody needs it."""

    def __init__(self, message: str = "", kind: str = "") -> None:
        super().__init__(message)
        self.kind = kind
