"""``sensor_quality_node``: the sensor-quality library served over ROS 2.

Node name ``sensor_quality``; services (relative to the node, so a namespace prefixes them):

- ``~/envelope`` (rpa_interfaces/srv/SensorQualityEnvelope): default ``/sensor_quality/envelope``
- ``~/point``    (rpa_interfaces/srv/SensorQualityPoint):    default ``/sensor_quality/point``
- ``~/size``     (rpa_interfaces/srv/SensorQualitySize):     default ``/sensor_quality/size``

A bad request is answered with ``success=false`` and the reason in ``message``; the node
logs it (throttled), counts it in /diagnostics and keeps serving. Sizes (tasks, grid points)
are checked before anything is allocated, and a result that is not finite is an error.

Each service has its own mutually exclusive callback group and the node spins on a
multi-threaded executor, so a long envelope does not hold up /point or /size (two envelopes
still run one after the other, which bounds the memory a burst of them can take).
"""

from __future__ import annotations

import array
import time
from collections.abc import Callable

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rpa_common.diagnostics import OK, WARN, Diagnostics
from rpa_common.errors import UserError
from rpa_common.log import SafeLog
from rpa_common.node_main import run_node
from rpa_common.params import Param, ParamSpec

from rpa_interfaces.srv import SensorQualityEnvelope, SensorQualityPoint, SensorQualitySize
from rpa_sensor_quality.camera_db import load_database, resolve_camera
from rpa_sensor_quality.criteria import MAX_TASKS, Criteria, Target, get_criteria
from rpa_sensor_quality.envelope import MAX_GRID_POINTS, envelope, grid_axes, point
from rpa_sensor_quality.errors import SensorQualityError
from rpa_sensor_quality.optics import Camera, target_size

PARAMETERS = ParamSpec(
    Param("camera_db_file", "", "a camera database YAML extending the shipped one"),
    Param("max_grid_points", MAX_GRID_POINTS, "largest tasks x altitudes x ground ranges one envelope request "
          "may ask for", 1, 50_000_000, live=True),
    Param("max_tasks", MAX_TASKS, "most tasks (or custom thresholds) one request may ask for", 1, 1_000_000,
          live=True),
    notes="Services: ~/envelope, ~/point, ~/size (default /sensor_quality/envelope, /point, /size).",
)


class SensorQualityNode(Node):
    def __init__(self) -> None:
        super().__init__("sensor_quality")
        p = PARAMETERS.declare(self)
        db_file, self.max_grid_points, self.max_tasks = p["camera_db_file"], p["max_grid_points"], p["max_tasks"]
        self.log = SafeLog(self.get_logger)
        self.db = load_database(db_file or None)
        self.diag = Diagnostics(self, "sensor quality")
        self.diag.set("cameras", len(self.db.cameras))
        self.diag.status(OK, "serving")
        for srv_type, name, handler in ((SensorQualityEnvelope, "envelope", self._envelope),
                                        (SensorQualityPoint, "point", self._point),
                                        (SensorQualitySize, "size", self._size)):
            self.create_service(srv_type, f"~/{name}", self._wrap(name, handler),
                                callback_group=MutuallyExclusiveCallbackGroup())
        PARAMETERS.watch(self, self._on_parameters)
        self.log.info(f"serving {self.resolve_service_name('~/envelope')} (+ point, size) with "
                      f"{len(self.db.cameras)} cameras", throttle=False)

    def _on_parameters(self, changes: dict) -> None:
        """The live limits (checked by PARAMETERS.watch); the next request uses them."""
        self.max_grid_points = int(changes.get("max_grid_points", self.max_grid_points))
        self.max_tasks = int(changes.get("max_tasks", self.max_tasks))

    def _wrap(self, name: str, handler: Callable) -> Callable:
        def callback(request: object, response: object) -> object:
            t0 = time.perf_counter()
            self.diag.count(f"{name} requests")
            try:
                handler(request, response)
                response.success = True
            except UserError as exc:
                self._fail(name, response, str(exc))
            except Exception as exc:  # a bug must not take the service down
                self.diag.count("internal errors")
                self.log.error(f"{name}: internal error: {exc!r}", key=f"{name} internal error")
                self._fail(name, response, f"internal error: {exc!r}")
            self.diag.set(f"{name} last latency (ms)", (time.perf_counter() - t0) * 1e3)
            return response

        return callback

    def _fail(self, name: str, response: object, message: str) -> None:
        response.success = False
        response.message = message
        self.diag.error(f"{name} rejected", f"{name}: {message}")
        self.diag.status(WARN, f"last {name} request rejected")
        self.log.warning(f"{name} request rejected: {message}")

    # ---- translation ----------------------------------------------------------------------
    def _camera(self, req: object) -> Camera:
        return resolve_camera(self.db, req.camera_id.strip(), req.image_width_px, req.image_height_px,
                              req.hfov_deg, req.sensor_width_mm, req.focal_length_mm)

    @staticmethod
    def _look(req: object) -> float | None:
        if req.fixed_look_angle:
            return float(req.look_angle_deg)
        if req.look_angle_deg != 0.0:
            raise SensorQualityError(f"look_angle_deg is {req.look_angle_deg:g} but fixed_look_angle is false "
                                     "(set it true for a fixed gimbal, or leave look_angle_deg 0)")
        return None

    def _target_criteria(self, req: object) -> tuple[Target, Criteria]:
        target = Target(req.target_height_m, req.target_width_m)
        return target, get_criteria(req.criteria, req.tasks, req.n50_cycles, max_tasks=self.max_tasks)

    def _envelope(self, req: SensorQualityEnvelope.Request, res: SensorQualityEnvelope.Response) -> None:
        cam = self._camera(req)
        target, crit = self._target_criteria(req)
        alt, gr = grid_axes((req.altitude_min_m, req.altitude_max_m, req.altitude_steps),
                            (req.ground_range_min_m, req.ground_range_max_m, req.ground_range_steps),
                            len(crit.tasks), self.max_grid_points)
        env = envelope(cam, target, crit, alt, gr, req.required_probability, self._look(req),
                       max_points=self.max_grid_points, max_tasks=self.max_tasks)
        _fill_camera(res, cam)
        res.image_width_px, res.image_height_px = cam.width_px, cam.height_px
        res.target_critical_dimension_m = target.critical_dimension_m
        res.altitude_m = _f64(env.altitude_m)
        res.ground_range_m = _f64(env.ground_range_m)
        res.tasks = list(env.tasks)
        res.threshold_unit = crit.unit
        res.task_thresholds = [lim.threshold for lim in env.limits]
        res.probability = array.array("f", env.probability.astype(np.float32).tobytes())
        res.gsd_avg_m = array.array("f", env.gsd_avg_m.astype(np.float32).tobytes())
        res.max_altitude_m = [lim.max_altitude_m for lim in env.limits]
        res.max_ground_range_m = [lim.max_ground_range_m for lim in env.limits]
        res.limit_altitude_low_m = _f64(np.concatenate([lim.limit_low_m for lim in env.limits]))
        res.limit_altitude_high_m = _f64(np.concatenate([lim.limit_high_m for lim in env.limits]))
        res.footprint_width_m = [lim.footprint.near_width_m for lim in env.limits]
        res.footprint_height_m = [lim.footprint.length_m for lim in env.limits]
        res.compute_time_ms = env.compute_time_s * 1e3
        self.diag.set("envelope compute (ms)", res.compute_time_ms)
        more = f" (+{len(env.limits) - 8} more)" if len(env.limits) > 8 else ""
        res.message = (f"{len(env.tasks)} tasks x {alt.size} x {gr.size}; max altitude " + ", ".join(
            f"{lim.task} {lim.max_altitude_m:.2f} m" for lim in env.limits[:8]) + more)

    def _point(self, req: SensorQualityPoint.Request, res: SensorQualityPoint.Response) -> None:
        cam = self._camera(req)
        target, crit = self._target_criteria(req)
        r = point(cam, req.altitude_m, req.ground_range_m, self._look(req), target, crit, max_tasks=self.max_tasks)
        geo, fp = r.gsd.geometry, r.footprint
        _fill_camera(res, cam)
        res.slant_range_m = float(geo.slant_range_m)
        res.look_angle_deg = float(geo.look_angle_deg)
        res.gsd_h_m, res.gsd_v_m, res.gsd_avg_m = float(r.gsd.h_m), float(r.gsd.v_m), float(r.gsd.avg_m)
        res.pixel_density_px_per_m = 1.0 / res.gsd_avg_m
        res.target_critical_dimension_m = target.critical_dimension_m
        res.cycles = r.cycles
        res.tasks = list(crit.tasks)
        res.threshold_unit = crit.unit
        res.task_thresholds = [crit.threshold(t) for t in crit.tasks]
        res.probability = [r.probability[t] for t in crit.tasks]
        res.footprint_near_m, res.footprint_far_m = fp.near_m, fp.far_m
        res.footprint_near_width_m, res.footprint_far_width_m = fp.near_width_m, fp.far_width_m
        res.footprint_area_m2 = fp.area_m2
        res.message = f"GSD_avg {res.gsd_avg_m * 1e3:.3f} mm/px, N {r.cycles:.2f} cycles"

    def _size(self, req: SensorQualitySize.Request, res: SensorQualitySize.Response) -> None:
        cam = self._camera(req)
        s = target_size(cam, req.bbox_width_px, req.bbox_height_px, req.altitude_m, req.ground_range_m,
                        self._look(req))
        res.gsd_h_m, res.gsd_v_m = s.gsd_h_m, s.gsd_v_m
        res.width_m, res.height_m = s.width_m, s.height_m
        res.critical_dimension_m = s.critical_dimension_m
        res.message = f"{s.width_m:.4g} m x {s.height_m:.4g} m"


def _fill_camera(res: object, cam: Camera) -> None:
    res.camera_id = cam.camera_id
    res.hfov_deg = cam.hfov_deg
    res.vfov_deg = cam.vfov_deg


def _f64(a: np.ndarray) -> array.array:
    return array.array("d", np.ascontiguousarray(a, dtype=np.float64).tobytes())


def main(argv: list[str] | None = None) -> int:
    return run_node(SensorQualityNode, "Sensor-quality services: GSD, Johnson-criteria probabilities and the "
                    "operational envelope (thesis ch. 4).", argv, parameters_help=PARAMETERS.help(),
                    multithreaded=True)


if __name__ == "__main__":
    raise SystemExit(main())

