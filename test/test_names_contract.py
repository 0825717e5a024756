"""The suite's topic and frame names have one home, rpa_common.names (issue 13 item 9).

A node, the recorder, the analysis or the sim that spells a topic (or a vehicle frame id) as a
string literal instead of importing it from names would silently keep the old name after a
rename; so would a shipped bring-up YAML naming a topic names does not know. And a shipped
parameters file keyed ``node:`` instead of ``/**/node:`` is ignored under a namespace.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import yaml

from rpa_common import names

ROOT = Path(__file__).resolve().parents[1]
NAMES_PY = ROOT / "src" / "rpa_common" / "rpa_common" / "names.py"
TOPICS = {v for k, v in vars(names).items() if k.isupper() and isinstance(v, str) and not k.endswith("_FRAME")}
FRAMES = {names.BASE_FRAME, names.CAMERA_FRAME}  # "map", "odom", "board" are too common as plain words
# a relative or absolute name under one of the suite's topic trees, e.g. "vps/foo" or "/camera/bar"
TOPIC_LIKE = re.compile(r"^/?(?:[a-z0-9_]+/)*(?:vps|camera|autopilot)/[a-z0-9_/]+$")


def _docstrings(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
            ids.add(id(body[0].value))
    return ids


def literal_names(path: Path) -> list[str]:
    """``file:line: 'literal'`` for each string constant in ``path`` that is a topic or frame name."""
    tree = ast.parse(path.read_text(), str(path))
    docs = _docstrings(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            v = node.value
            if v in TOPICS or v in FRAMES or TOPIC_LIKE.match(v):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {v!r}")
    return sorted(found, key=lambda f: int(f.split(":")[1]))


def _package_sources() -> list[Path]:
    return sorted(p for p in (ROOT / "src").glob("*/rpa_*/**/*.py") if p != NAMES_PY)


def test_the_checker_finds_a_literal(tmp_path):
    bad = ROOT / "test" / "_names_contract_probe.py"  # under ROOT for relative_to
    try:
        bad.write_text('pub = node.create_publisher(T, "vps/target/pose", 10)\nframe = "base_link"\n'
                       'other = "uav1/vps/new_topic"\nfine = names.VPS_STATUS\n')
        assert [f.split(": ", 1)[1] for f in literal_names(bad)] == [
            "'vps/target/pose'", "'base_link'", "'uav1/vps/new_topic'"]
    finally:
        bad.unlink()


def test_no_topic_or_frame_literal_outside_names():
    sources = _package_sources()
    assert len(sources) > 50 and any(p.name == "vps_node.py" for p in sources)
    found = [f for p in sources for f in literal_names(p)]
    assert not found, "use rpa_common.names instead of these literals:\n" + "\n".join(found)


def _bringup_yamls() -> list[Path]:
    return sorted((ROOT / "src" / "rpa_vision_bringup" / "config").glob("*.yaml"))


def test_bringup_yamls_name_only_known_topics():
    files = _bringup_yamls()
    assert files
    for path in files:
        data = yaml.safe_load(path.read_text())
        for proc in data.get("processes", []):
            params = proc.get("params") or {}
            topics = list(params.get("topics", [])) + list((proc.get("remaps") or {}).values())
            topics += [v for k, v in params.items() if k.endswith("_topic") and isinstance(v, str) and v]
            unknown = [t for t in topics if t not in TOPICS]
            assert not unknown, f"{path.name} {proc['name']}: topics not in rpa_common.names: {unknown}"
            for key in ("frame_id", "base_frame_id", "camera_frame_id"):
                if key in params:  # a vehicle frame, possibly prefixed (uav1/base_link)
                    assert params[key].rsplit("/", 1)[-1] in names.VEHICLE_FRAMES, (path.name, key)


def test_shipped_params_files_apply_in_any_namespace():
    files = sorted(p for p in (ROOT / "src").glob("*/config/*.yaml")
                   if "ros__parameters" in p.read_text())
    assert len(files) >= 4
    for path in files:
        keys = list(yaml.safe_load(path.read_text()))
        assert keys and all(k.startswith("/**/") or k == "/**" for k in keys), \
            f"{path.relative_to(ROOT)}: keyed {keys}; a key without /** is ignored under a namespace"
