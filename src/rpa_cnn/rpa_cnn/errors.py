"""The one error class for everything a user of rpa_cnn can get wrong.

A bad dataset (empty, one class, every file corrupt), a bad model or training config, a
missing or mismatched model file and a bad input image all raise :class:`CnnError`; CLIs
show it as one line and exit 2, services answer ``success=false`` with its message.
"""

from __future__ import annotations

from rpa_common.errors import UserError


class CnnError(UserError):
    """A user-caused problem in rpa_cnn (dataset, config, model file or input image)."""
