import pytest
from rpa_common.cli import cli_main, parse_cli_args, strip_ros_args
from rpa_common.errors import UserError


def test_user_error_is_one_line_and_exit_2(capsys):
    def fn(argv):
        raise UserError("board not found in any of 3 images")

    assert cli_main(fn, [], prog="tool") == 2
    err = capsys.readouterr().err
    assert err == "tool: error: board not found in any of 3 images\n"


def test_missing_file_is_one_line(capsys, tmp_path):
    def fn(argv):
        open(tmp_path / "nope.yaml")  # noqa: SIM115

    assert cli_main(fn, [], prog="tool") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tool: error: No such file or directory") and "nope.yaml" in err
    assert "\n" not in err


def test_return_code_passes_through_and_bugs_keep_their_traceback():
    assert cli_main(lambda argv: 3, []) == 3
    assert cli_main(lambda argv: None, []) == 0
    with pytest.raises(ZeroDivisionError):
        cli_main(lambda argv: 1 / 0, [])


def test_keyboard_interrupt_exits_130():
    def fn(argv):
        raise KeyboardInterrupt

    assert cli_main(fn, []) == 130


def test_strip_ros_args_matches_the_rclpy_rule():
    from rclpy.utilities import remove_ros_args

    for argv in (["x", "--duration", "1", "--ros-args", "-r", "__node:=a", "-p", "x:=1"],
                 ["x", "--ros-args", "-p", "a:=1", "--", "--url", "u"], ["x", "--json"]):
        assert strip_ros_args(argv) == remove_ros_args(argv)


def test_parse_cli_args_drops_ros_args_and_reads_sys_argv_when_none(monkeypatch):
    import argparse

    p = argparse.ArgumentParser(prog="tool")
    p.add_argument("--n", type=int, default=0)
    p.add_argument("name")
    args = parse_cli_args(p, ["a", "--ros-args", "-r", "__node:=x", "--", "--n", "3"])
    assert (args.name, args.n) == ("a", 3)
    monkeypatch.setattr("sys.argv", ["tool", "b", "--n", "5", "--ros-args", "-p", "use_sim_time:=true"])
    args = parse_cli_args(p, None)
    assert (args.name, args.n) == ("b", 5)


def test_parse_cli_args_refuses_a_ros_parameter_a_plain_cli_never_reads():
    import argparse

    p = argparse.ArgumentParser(prog="tool")
    p.add_argument("--url", default="")
    with pytest.raises(UserError, match=r"^unknown parameter 'url': tool takes no ROS parameters; its options are "):
        parse_cli_args(p, ["--ros-args", "-r", "__node:=x", "-p", "url:=udpin:0.0.0.0:1"])


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_signal_stop_turns_the_signal_into_a_request_and_the_loop_ends_cleanly(sig):
    import signal
    import subprocess
    import sys

    code = ("import sys, time\n"
            "from rpa_common.cli import SignalStop\n"
            "stop = SignalStop()\n"
            "print('ready', flush=True)\n"
            "t0 = time.monotonic()\n"
            "while not stop.requested and time.monotonic() - t0 < 30:\n"
            "    time.sleep(0.01)\n"
            "print('stopped' if stop.requested else 'timed out', flush=True)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(getattr(signal, sig))
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert out.strip() == "stopped"
    assert proc.returncode == 0  # not killed by the signal, no KeyboardInterrupt traceback


def test_read_user_file_gives_the_text_or_one_line_in_the_callers_error_class(tmp_path):
    from rpa_common.errors import read_user_file

    class ToolError(UserError):
        pass

    f = tmp_path / "cam.yaml"
    f.write_text("a: 1\n")
    assert read_user_file(f, "camera file", ToolError) == "a: 1\n"
    with pytest.raises(ToolError, match=rf"^camera file not found: {tmp_path}/nope\.yaml$"):
        read_user_file(tmp_path / "nope.yaml", "camera file", ToolError)
    with pytest.raises(ToolError, match=rf"^cannot read camera file {tmp_path}: it is a directory, not a regular "):
        read_user_file(tmp_path, "camera file", ToolError)
