import os
import pwd
from pathlib import Path

import pytest
import yaml
from rpa_common.errors import UserError

from rpa_vision_bringup.bringup_config import load, resolve_path
from rpa_vision_bringup.deploy import main as deploy_main
from rpa_vision_bringup.deploy import render_unit

ROOT = Path(__file__).resolve().parents[3]


def test_installed_unit_points_at_this_checkout(tmp_path):
    dest = tmp_path / "rpa-vision.service"
    user = pwd.getpwuid(os.getuid()).pw_name
    os.environ["RPA_ROOT"] = str(ROOT)
    assert deploy_main(["install", "--user", user, "--dest", str(dest), "--domain-id", "7"]) == 0
    unit = dest.read_text()
    assert f"ExecStart={ROOT}/rpa run rpa_vision_bringup bringup package://rpa_vision_bringup/config/pi_vps.yaml" \
        in unit
    assert f"User={user}" in unit and "Environment=ROS_DOMAIN_ID=7" in unit and "KillSignal=SIGINT" in unit
    assert "@" not in unit.replace("@rpa", "")


def test_bad_deploy_input(tmp_path, capsys):
    with pytest.raises(UserError, match="not an rpa-vision checkout"):
        render_unit("x", tmp_path, "pi", "c")
    with pytest.raises(UserError, match="domain id"):
        render_unit("x", ROOT, "pi", "c", domain_id=300)
    assert deploy_main(["install", "--user", "no_such_user_xyz", "--dest", str(tmp_path / "u")]) == 2
    assert capsys.readouterr().err.strip() == "deploy: error: no such user: no_such_user_xyz"


def test_pi_bringup_file_is_valid_and_matches_the_nodes_parameters():
    b = load(resolve_path("package://rpa_vision_bringup/config/pi_vps.yaml", Path.cwd()))
    names = [p.name for p in b.processes]
    assert names == ["camera", "vps_node", "mavlink_bridge", "recorder"]
    assert all(b.respawn[n] for n in names[:3])
    for spec in b.processes:
        spec.command()  # every executable resolves like ros2 run
    # the params files it names exist and are for the node names used here
    for spec in b.processes:
        if "--params-file" in spec.ros_args:
            data = yaml.safe_load(Path(spec.ros_args[1]).read_text())
            # keyed /**/<node>: applied in any namespace (bringup --namespace, a fleet)
            assert f"/**/{spec.name}" in data, f"{spec.ros_args[1]} has no section for node '/**/{spec.name}'"
