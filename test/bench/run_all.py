"""Run benchmark scripts: ``./rpa bench`` (all), ``./rpa bench vps renderer``, ``./rpa bench --quick``.

Each ``bench_<name>.py`` prints its own table and writes ``bench_results/<name>.json``.
Extra flags (``--quick`` ...) are passed to every script that is run. ``soak`` (30 minutes) and
``sitl`` (ArduCopter SITL in real time, about 25 minutes) run only when named: ``./rpa bench soak``
(``--quick``: 3 minutes), ``./rpa bench sitl`` (``--quick``: about 3 minutes).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
LONG = {"bench_soak", "bench_sitl"}  # run only when named (30 and ~25 minutes)


def main(argv: list[str]) -> int:
    names = [a for a in argv if not a.startswith("-")]
    flags = [a for a in argv if a.startswith("-")]
    if "-h" in flags or "--help" in flags:
        print(__doc__)
        print("available:", ", ".join(p.stem[6:] for p in sorted(HERE.glob("bench_*.py"))))
        return 0
    if not names or names == ["all"]:
        # The long ones run only when named (./rpa bench soak, ./rpa bench sitl).
        scripts = [p for p in sorted(HERE.glob("bench_*.py")) if p.stem not in LONG]
    else:
        scripts = [HERE / f"bench_{n}.py" for n in names]
    missing = [s.stem[6:] for s in scripts if not s.exists()]
    if missing:
        have = ", ".join(p.stem[6:] for p in sorted(HERE.glob("bench_*.py")))
        print(f"rpa bench: error: no benchmark named {', '.join(missing)} (have: {have})", file=sys.stderr)
        return 2
    failed = []
    for s in scripts:
        print(f"\n=== {s.stem} {' '.join(flags)} ===", flush=True)
        t0 = time.monotonic()
        rc = subprocess.call([sys.executable, str(s), *flags])
        print(f"=== {s.stem}: exit {rc} in {time.monotonic() - t0:.1f} s ===", flush=True)
        if rc:
            failed.append(s.stem)
    if failed:
        print(f"rpa bench: failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
