"""rpa_common.package_url against the ament index itself."""

from __future__ import annotations

from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory
from rpa_common.package_url import PackageNotFound, is_package_url, resolve_package_url


def test_a_package_url_is_the_file_under_the_packages_share_directory():
    got = resolve_package_url("package://rpa_common/package.xml")
    assert got == Path(get_package_share_directory("rpa_common")) / "package.xml" and got.is_file()
    assert resolve_package_url("package://rpa_vision_bringup/config/pi_vps.yaml").is_file()


def test_an_unknown_package_says_which_and_other_schemes_are_not_package_urls():
    with pytest.raises(PackageNotFound, match=r"^package 'no_such_pkg' not found$"):
        resolve_package_url("package://no_such_pkg/x.yaml")
    assert not is_package_url("file:///tmp/x.yaml") and not is_package_url("/tmp/package://x")
    with pytest.raises(ValueError, match="not a package:// URL"):
        resolve_package_url("file:///tmp/x.yaml")

