"""``bringup FILE``: start the processes of a bring-up file and keep them running.

The deployment entry point (a systemd unit runs it on the companion computer).
Processes marked ``respawn`` are restarted when they die, with a backoff of 1, 2,
4 ... 30 s; any other process dying stops the whole bring-up with exit code 1.
A process that exits with code 2 (the suite's start-up refusal: a bad parameter, a missing
camera_info file) is not restarted, whether marked ``respawn`` or not, since it would only be
refused again: the bring-up says so with that process's last line and stops with exit code 2
(which the systemd unit does not restart either: ``RestartPreventExitStatus=2``).
SIGINT/SIGTERM stop every process cleanly (exit 0).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import SignalStop, cli_main

from rpa_vision_bringup.bringup_config import CONFIG_ERROR_EXIT, load, resolve_path
from rpa_vision_bringup.runner import Runner

MAX_BACKOFF_S = 30.0


def _run(argv: Sequence[str] | None) -> int:
    p = argparse.ArgumentParser(prog="bringup", description=__doc__.split("\n\n")[0])
    p.add_argument("file", help="bring-up YAML (a path or package://PKG/path)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0 = run until stopped)")
    p.add_argument("--check", action="store_true", help="validate the file and print the commands, start nothing")
    p.add_argument("--namespace", default=None, metavar="NS",
                   help="start every node under this namespace instead of the file's (e.g. uav2: one more vehicle)")
    args = p.parse_args(argv)
    b = load(resolve_path(args.file, Path.cwd()), args.namespace)
    if args.check:
        for spec in b.processes:
            print(f"{spec.name}: {' '.join(spec.command())}" + ("  [respawn]" if b.respawn[spec.name] else ""))
        return 0
    os.environ.update(b.env)
    stop = SignalStop()
    t0 = time.monotonic()
    rc = 0
    with Runner() as run:
        live = {spec.name: (spec, run.start(spec)) for spec in b.processes}
        backoff = dict.fromkeys(live, 1.0)
        pending: dict[str, float] = {}
        print(f"bringup: started {', '.join(live)}", flush=True)
        while not stop.requested and not (args.duration and time.monotonic() - t0 >= args.duration):
            time.sleep(0.2)
            now = time.monotonic()
            for name, (_spec, proc) in list(live.items()):
                code = proc.poll()
                if code is None or name in pending:
                    continue
                if code == CONFIG_ERROR_EXIT:
                    last = next((ln for ln in reversed(run.captured.get(name, [])) if ln.strip()), "")
                    print(f"bringup: {name} refused to start (exit code 2: {last.strip() or 'no output'}); "
                          "not restarting it: stopping", flush=True)
                    stop.requested = True
                    rc = CONFIG_ERROR_EXIT
                    break
                if not b.respawn[name]:
                    print(f"bringup: {name} exited with code {code}; stopping", flush=True)
                    stop.requested = True
                    rc = 1
                    break
                pending[name] = now + backoff[name]
                print(f"bringup: {name} exited with code {code}; restarting in {backoff[name]:g} s", flush=True)
                backoff[name] = min(MAX_BACKOFF_S, backoff[name] * 2)
            for name, when in list(pending.items()):
                if now >= when and not stop.requested:
                    spec = live[name][0]
                    live[name] = (spec, run.start(spec))
                    del pending[name]
    print("bringup: stopped", flush=True)
    return rc


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="bringup")


if __name__ == "__main__":
    raise SystemExit(main())
