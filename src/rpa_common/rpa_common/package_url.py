"""``package://PKG/rel/path`` -> ``<share of PKG>/rel/path``, through the ament index: the one home.

The scheme is ROS's (resource_retriever, camera_info_manager); bring-up files and
camera_info_url use it. Callers that accept other schemes check :func:`is_package_url`
first and wrap :class:`PackageNotFound` into their own error with their context.
"""

from __future__ import annotations

from pathlib import Path

SCHEME = "package://"


class PackageNotFound(LookupError):
    """The URL names a package the ament index does not know; str() is "package 'PKG' not found"."""


def is_package_url(url: str) -> bool:
    return url.startswith(SCHEME)


def resolve_package_url(url: str) -> Path:
    """The file a ``package://`` URL names (it need not exist); raises :class:`PackageNotFound`."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    if not is_package_url(url):
        raise ValueError(f"not a {SCHEME} URL: {url}")
    pkg, _, rel = url.removeprefix(SCHEME).partition("/")
    try:
        return Path(get_package_share_directory(pkg)) / rel
    except PackageNotFoundError:
        raise PackageNotFound(f"package '{pkg}' not found") from None
