"""The vehicle's true state in ArduPilot's SITL, read off its MAVLink stream (sim only).

SITL streams ``SIM_STATE`` (id 108) on request: the simulated vehicle's attitude quaternion
(body FRD in NED), body rates, NED velocity and position. Its position is geodetic; the
integer fields ``lat_int`` / ``lon_int`` (1e-7 deg, about 1.1 cm) are the precise ones (the float
``lat`` / ``lon`` are float32 degrees: about 0.4 m). Nothing here is known to ``bridge_node`` or
``vps_node``: this is the world's side of the loop.

- :func:`ned_from_geodetic` turns a position into metres north/east/down of a reference point,
  with the flat-earth scaling ArduPilot itself uses over short distances.
- :class:`TruthFilter` removes the 1e-7 deg quantisation of the position by integrating SITL's
  own (exact, float) velocity and pulling gently towards each quantised fix: the smoothed
  position is good to about a millimetre where the raw one steps by a centimetre.
- :class:`TruthState` is one sample, with :meth:`TruthState.predict` (constant velocity and body
  rate) to the instant a camera frame shows.
- :class:`TruthHistory` keeps the recent samples for "the state at wall time t".
"""

from __future__ import annotations

import bisect
import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np
from rpa_common.rotations import matrix_from_quaternion, quat_xyzw_from_wxyz, so3_exp

LAT_LON_SCALE_M = 0.011131884502145034
"""Metres per 1e-7 degree of latitude (ArduPilot's LOCATION_SCALING_FACTOR, from its WGS-84 radius)."""
SIM_STATE_ID = 108


def ned_from_geodetic(lat_e7: float, lon_e7: float, alt_m: float,
                      ref_lat_e7: float, ref_lon_e7: float, ref_alt_m: float) -> np.ndarray:
    """Metres north, east and down of the reference (lat/lon in 1e-7 degrees, altitudes AMSL, m)."""
    north = (lat_e7 - ref_lat_e7) * LAT_LON_SCALE_M
    mid_lat = math.radians((lat_e7 + ref_lat_e7) * 0.5e-7)
    east = (lon_e7 - ref_lon_e7) * LAT_LON_SCALE_M * max(math.cos(mid_lat), 0.01)
    return np.array([north, east, ref_alt_m - alt_m])


@dataclass(frozen=True)
class TruthState:
    """The true vehicle state at wall time ``t`` (s, ``time.time()`` clock).

    ``p_ned``: base_link position (m) relative to the reference; ``v_ned`` (m/s); ``q_wxyz``: body
    FRD in NED; ``gyro_frd``: body rates (rad/s)."""

    t: float
    p_ned: np.ndarray
    v_ned: np.ndarray
    q_wxyz: np.ndarray
    gyro_frd: np.ndarray

    @property
    def R_ned_frd(self) -> np.ndarray:
        return matrix_from_quaternion(quat_xyzw_from_wxyz(self.q_wxyz))

    @property
    def yaw_deg(self) -> float:
        R = self.R_ned_frd
        return math.degrees(math.atan2(R[1, 0], R[0, 0]))

    def predict(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(p_ned, R_ned_frd)`` at wall time ``t``: constant velocity and body rate from this sample."""
        dt = t - self.t
        return self.p_ned + self.v_ned * dt, self.R_ned_frd @ so3_exp(self.gyro_frd * dt)


class TruthFilter:
    """Velocity-aided smoothing of SITL's quantised position (see the module doc).

    Between two samples the position advances by the mean of their velocities; each quantised fix
    then pulls it by ``gain``. A fix further than ``reset_m`` away (a teleport, a SITL restart)
    restarts the filter on it."""

    def __init__(self, gain: float = 0.01, reset_m: float = 0.25) -> None:
        self.gain = gain
        self.reset_m = reset_m
        self._p: np.ndarray | None = None
        self._v = np.zeros(3)
        self._t = 0.0

    def update(self, t: float, p_fix: np.ndarray, v: np.ndarray) -> np.ndarray:
        p_fix = np.asarray(p_fix, dtype=float)
        v = np.asarray(v, dtype=float)
        if self._p is None or not 0.0 <= t - self._t < 1.0:
            self._p = p_fix.copy()
        else:
            p = self._p + 0.5 * (self._v + v) * (t - self._t)
            if np.linalg.norm(p - p_fix) > self.reset_m:
                p = p_fix.copy()
            else:
                p = p + self.gain * (p_fix - p)
            self._p = p
        self._v, self._t = v, t
        return self._p.copy()


class TruthHistory:
    """Thread-safe recent :class:`TruthState` samples, oldest first (``maxlen`` of them)."""

    def __init__(self, maxlen: int = 4000) -> None:
        self._lock = threading.Lock()
        self._states: deque[TruthState] = deque(maxlen=maxlen)
        self._times: deque[float] = deque(maxlen=maxlen)
        self.received = 0

    def add(self, s: TruthState) -> None:
        with self._lock:
            if self._times and s.t <= self._times[-1]:
                return
            self._states.append(s)
            self._times.append(s.t)
            self.received += 1

    def latest(self) -> TruthState | None:
        with self._lock:
            return self._states[-1] if self._states else None

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """``(p_ned, R_ned_frd)`` at wall time ``t``, predicted from the newest sample at or before it
        (or from the oldest, when ``t`` is older than everything kept); None before any sample."""
        with self._lock:
            if not self._states:
                return None
            i = bisect.bisect_right(self._times, t) - 1
            s = self._states[max(i, 0)]
        return s.predict(t)

    def samples(self) -> list[TruthState]:
        with self._lock:
            return list(self._states)


def state_from_sim_state(m: object, t: float, ref: tuple[float, float, float], filt: TruthFilter) -> TruthState:
    """A :class:`TruthState` from a pymavlink SIM_STATE received at wall time ``t``, relative to
    ``ref`` = (lat 1e-7 deg, lon 1e-7 deg, alt m AMSL), through ``filt``."""
    lat = getattr(m, "lat_int", 0) or round(m.lat * 1e7)  # type: ignore[attr-defined]
    lon = getattr(m, "lon_int", 0) or round(m.lon * 1e7)  # type: ignore[attr-defined]
    v = np.array([m.vn, m.ve, m.vd], dtype=float)  # type: ignore[attr-defined]
    p = filt.update(t, ned_from_geodetic(lat, lon, m.alt, *ref), v)  # type: ignore[attr-defined]
    q = np.array([m.q1, m.q2, m.q3, m.q4], dtype=float)  # type: ignore[attr-defined]
    q /= max(float(np.linalg.norm(q)), 1e-12)
    gyro = np.array([m.xgyro, m.ygyro, m.zgyro], dtype=float)  # type: ignore[attr-defined]
    return TruthState(t, p, v, q, gyro)
