"""rpa_common.names: the one home for topic and frame names."""

import pytest

from rpa_common import names


def test_topics_relative_except_the_conventional_absolute_ones():
    topics = {k: v for k, v in vars(names).items() if k.isupper() and isinstance(v, str) and not k.endswith("_FRAME")}
    absolute = {k for k, v in topics.items() if v.startswith("/")}
    assert absolute == {"DIAGNOSTICS", "TF", "TF_STATIC", "CLOCK"}
    assert len(set(topics.values())) == len(topics)  # no two constants name the same topic


@pytest.mark.parametrize(("ns", "want"), [("", ""), ("/", ""), ("uav1", "/uav1"), ("/uav1/", "/uav1"),
                                          ("fleet/uav_2", "/fleet/uav_2")])
def test_normalize_namespace(ns, want):
    assert names.normalize_namespace(ns) == want


@pytest.mark.parametrize("bad", ["1uav", "uav-1", "a//b", "u av"])
def test_normalize_namespace_refuses_what_ros_refuses(bad):
    with pytest.raises(ValueError, match="namespace"):
        names.normalize_namespace(bad)


def test_resolve_puts_relative_names_under_the_namespace_only():
    assert names.resolve(names.VPS_TARGET_POSE) == "/vps/target/pose"
    assert names.resolve(names.VPS_TARGET_POSE, "uav1") == "/uav1/vps/target/pose"
    assert names.resolve(names.CAMERA_IMAGE, "/uav2/") == "/uav2/camera/image_raw"
    assert names.resolve(names.DIAGNOSTICS, "/uav1") == "/diagnostics"
    assert names.resolve(names.TF, "/uav1") == "/tf"


def test_prefixed_frame():
    assert names.prefixed_frame(names.BASE_FRAME, "uav1") == "uav1/base_link"
    assert names.prefixed_frame(names.BASE_FRAME, "/uav1/") == "uav1/base_link"
    assert names.prefixed_frame(names.BASE_FRAME, "") == "base_link"
