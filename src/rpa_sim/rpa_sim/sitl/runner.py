"""ArduPilot's ArduCopter SITL as a process of the simulated flight (sim only).

:func:`find_binary` says which ``arducopter`` to run: the ``binary`` argument (``--sitl-binary``),
else ``$RPA_SITL_BINARY``, else ``../shared/sitl/arducopter`` beside the workspace when present.
Without one it raises :class:`SitlNotFound`, whose one line says how to get SITL.

:class:`SitlProcess` starts it in a scratch folder (its ``eeprom.bin`` and ``logs/`` stay there)
with ArduPilot's default copter parameters plus :data:`GPS_FREE_PARAMETERS`, on a free instance
(``-I N``: ports 5760 + 10 N on), in its own process group, and stops the group at the end.
SITL's serial ports, as the flight uses them:

- SERIAL0 (``tcp:5760+10N``): the ground station / pilot (and the judge's truth). SITL waits for
  this connection before its clock starts;
- SERIAL1 (``+2``): the sim camera's truth (``SIM_STATE``, requested per link);
- SERIAL2 (``+3``): ``bridge_node``, as TELEM2 on the aircraft.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from rpa_common.errors import UserError

ENV_BINARY = "RPA_SITL_BINARY"
SETUP_HINT = ("build ArduCopter SITL as ArduPilot documents it ('Setting up SITL on Linux': ./waf configure "
              "--board sitl && ./waf copter) and pass --sitl-binary build/sitl/bin/arducopter or set "
              f"{ENV_BINARY}")
DEFAULT_HOME = (-35.3632621, 149.1652374, 584.0, 353.0)
"""ArduPilot's default SITL location (CMAC, Canberra): lat, lon (deg), alt AMSL (m), heading (deg)."""

GPS_FREE_PARAMETERS: dict[str, float] = {
    # No GNSS at all: the EKF gets position, velocity, height and yaw from external navigation
    # (ArduPilot: 'Non-GPS navigation', EK3_SRCn_* = 6 ExternalNav; VISO_TYPE 1 = MAVLink).
    "GPS1_TYPE": 0,
    "VISO_TYPE": 1,
    "EK3_SRC1_POSXY": 6,
    "EK3_SRC1_VELXY": 6,
    "EK3_SRC1_POSZ": 6,
    "EK3_SRC1_VELZ": 6,
    "EK3_SRC1_YAW": 6,
    # the camera-to-estimate delay of the vision pipeline (ms); ArduPilot's default is 10
    "VISO_DELAY_MS": 40,
    # precision landing on the companion computer's LANDING_TARGET (PLND_TYPE 1 = MAVLink)
    "PLND_ENABLED": 1,
    "PLND_TYPE": 1,
    # SITL has no RC transmitter here: no throttle failsafe. ARMING_CHECK stays at ArduPilot's
    # default (all checks): a GPS-free vehicle on external nav passes them (after SITL's IMUs settle)
    "FS_THR_ENABLE": 0,
    # TELEM2 (SERIAL2) speaks MAVLink 2 to the companion computer
    "SERIAL2_PROTOCOL": 2,
}
SERIAL_OFFSETS = {"pilot": 0, "camera": 2, "bridge": 3}  # port = 5760 + 10 * instance + offset
START_TIMEOUT_S = 15.0


class SitlNotFound(UserError):
    """No SITL binary: one line that says how to get one."""


def default_binary() -> Path | None:
    """``../shared/sitl/arducopter`` beside the workspace root (``$RPA_ROOT``, else this checkout)."""
    roots = [Path(os.environ["RPA_ROOT"])] if os.environ.get("RPA_ROOT") else []
    roots.append(Path(__file__).resolve().parents[4])  # src/rpa_sim/rpa_sim/sitl/runner.py -> the checkout
    for root in roots:
        p = root.parent / "shared" / "sitl" / "arducopter"
        if p.is_file():
            return p
    return None


def find_binary(binary: str | os.PathLike | None = None) -> Path:
    """The SITL binary to run (see the module doc); :class:`SitlNotFound` when there is none."""
    named = binary or os.environ.get(ENV_BINARY) or None
    if named:
        p = Path(named).expanduser()
        if not p.is_file():
            raise SitlNotFound(f"SITL binary {p} does not exist: {SETUP_HINT}")
        if not os.access(p, os.X_OK):
            raise SitlNotFound(f"SITL binary {p} is not executable (chmod +x it)")
        return p
    p = default_binary()
    if p is None:
        raise SitlNotFound(f"no ArduCopter SITL found (--sitl-binary, ${ENV_BINARY} or ../shared/sitl/arducopter): "
                           f"{SETUP_HINT}")
    return p


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(first: int = 1, last: int = 60) -> int:
    """An instance whose TCP ports 5760-5763 (+10 N) are free, picked at random to keep parallel runs apart."""
    import random

    candidates = list(range(first, last + 1))
    random.shuffle(candidates)
    for n in candidates:
        if all(_port_free(5760 + 10 * n + k) for k in range(4)):
            return n
    raise UserError(f"no free SITL instance between {first} and {last} (TCP ports 5760 + 10 N all in use)")


def listening_tcp_ports() -> set[int]:
    """Local TCP ports in the LISTEN state (IPv4 and IPv6), from /proc/net/tcp*."""
    ports: set[int] = set()
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(name).read_text().splitlines()[1:]:
                f = line.split()
                if len(f) > 3 and f[3] == "0A":
                    ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


def _die_with_parent() -> None:
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class SitlProcess:
    """One ArduCopter SITL (see the module doc). Use as a context manager, or call start()/stop()."""

    def __init__(self, binary: Path, parameters: dict[str, float] | None = None, *,
                 home: tuple[float, float, float, float] = DEFAULT_HOME, instance: int | None = None,
                 speedup: float = 1.0, workdir: Path | None = None, keep_workdir: bool = False,
                 vicon: bool = False) -> None:
        self.binary = Path(binary)
        # vicon: SITL's own simulated motion capture feeds VISION_POSITION_ESTIMATE on SERIAL5 (as in
        # ArduPilot's VisionPosition autotest): the ideal external navigation, the baseline of the bench
        self.vicon = vicon
        self.parameters = {**GPS_FREE_PARAMETERS, **({"SERIAL5_PROTOCOL": 2} if vicon else {}), **(parameters or {})}
        self.home = home
        self.instance = free_instance() if instance is None else instance
        self.speedup = speedup
        self.workdir = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="rpa_sitl_"))
        self.keep_workdir = keep_workdir or workdir is not None
        self.proc: subprocess.Popen | None = None
        self.returncode: int | None = None

    def port(self, role: str) -> int:
        """TCP port of ``pilot`` (SERIAL0), ``camera`` (SERIAL1) or ``bridge`` (SERIAL2)."""
        return 5760 + 10 * self.instance + SERIAL_OFFSETS[role]

    def url(self, role: str) -> str:
        return f"tcp:127.0.0.1:{self.port(role)}"

    @property
    def log_path(self) -> Path:
        return self.workdir / "sitl.log"

    def command(self) -> list[str]:
        defaults = self.binary.parent / "copter.parm"
        files = [str(defaults)] if defaults.is_file() else []
        files.append(str(self.workdir / "rpa_gps_free.parm"))
        return [str(self.binary), "--model", "quad", "--speedup", f"{self.speedup:g}", "-I", str(self.instance),
                "--home", ",".join(f"{v:.7f}" if i < 2 else f"{v:g}" for i, v in enumerate(self.home)),
                "--defaults", ",".join(files), *(["--serial5=sim:vicon:"] if self.vicon else [])]

    def start(self) -> SitlProcess:
        self.workdir.mkdir(parents=True, exist_ok=True)
        (self.workdir / "rpa_gps_free.parm").write_text(
            "".join(f"{k} {v:g}\n" for k, v in self.parameters.items()))
        with contextlib.suppress(FileNotFoundError):
            (self.workdir / "eeprom.bin").unlink()  # a fresh start: the parameters above, nothing stored
        log = self.log_path.open("w")
        try:
            self.proc = subprocess.Popen(self.command(), cwd=self.workdir, stdout=log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, start_new_session=True,
                                         preexec_fn=_die_with_parent)  # noqa: PLW1509 - one C call
        except OSError as exc:
            raise UserError(f"cannot start SITL {self.binary}: {exc}") from None
        finally:
            log.close()
        self._wait_listening(self.port("pilot"))
        return self

    def _wait_listening(self, port: int) -> None:
        """Wait until SITL listens on ``port`` (read from /proc/net/tcp: a probe connection would be
        taken as the ground station's, and SITL's clock would start without it)."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                raise UserError(f"SITL exited at start with code {self.proc.returncode}: {self.tail()}")
            if port in listening_tcp_ports():
                return
            time.sleep(0.1)
        self.stop()
        raise UserError(f"SITL did not listen on tcp:{port} within {START_TIMEOUT_S:g} s: {self.tail()}")

    def tail(self, n: int = 5) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()[-n:]
        except OSError:
            return "(no log)"
        return " | ".join(lines) or "(empty log)"

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, grace_s: float = 5.0) -> int | None:
        """Stop SITL's process group (SIGTERM, then SIGKILL after ``grace_s``); its exit code."""
        if self.proc is None:
            return self.returncode
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(grace_s)
        self.returncode = self.proc.returncode
        if not self.keep_workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)
        return self.returncode

    def __enter__(self) -> SitlProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
