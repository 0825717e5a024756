"""The camera database: a YAML shipped in the package, extended or overridden by a user's file.

File format (both the shipped ``data/cameras.yaml`` and a user file)::

    cameras:
      my_camera:                       # id: lower case letters, digits, underscores
        name: My camera                # optional, free text
        source: where the numbers come from (optional, free text)
        image_width_px: 4000           # H_pix
        image_height_px: 3000          # V_pix
        # and the field of view, from exactly one of:
        hfov_deg: 73.7                 # a published horizontal FOV
        sensor_width_mm: 6.17          # or sensor width + true focal length (Pix4D / QGC style)
        focal_length_mm: 4.5
        camera_info: my_camera.yaml    # or a camera_calibration_parsers YAML (path relative to this file);
                                       # HFOV = 2 atan(W / (2 fx)), image size from the file

A user entry with the id of a shipped one replaces it. Unknown keys are errors (a typo must
not silently fall back to a default).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from rpa_common.errors import read_user_file

from rpa_camera.camera_model import CameraModel
from rpa_camera.errors import CameraInfoError
from rpa_sensor_quality import errors as chk
from rpa_sensor_quality.errors import SensorQualityError
from rpa_sensor_quality.optics import Camera

_ID = re.compile(r"^[a-z0-9_]+$")
_KEYS = {"name", "source", "notes", "image_width_px", "image_height_px", "hfov_deg", "sensor_width_mm",
         "focal_length_mm", "camera_info"}


def builtin_database_path() -> Path:
    return Path(str(resources.files("rpa_sensor_quality") / "data" / "cameras.yaml"))


def _read_yaml(path: Path, what: str) -> Any:
    text = read_user_file(path, what, SensorQualityError)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SensorQualityError(f"{what} {path} is not valid YAML: {str(exc).splitlines()[0]}") from None


def load_camera_info(path: str | Path, camera_id: str = "", name: str = "", source: str = "") -> Camera:
    """A camera from a camera_calibration_parsers YAML, read by rpa_camera's CameraModel (the one reader of
    camera_info in the suite); HFOV = 2 atan(W / (2 fx))."""
    path = Path(path)
    try:
        model = CameraModel.load(path)
    except CameraInfoError as exc:
        raise SensorQualityError(str(exc)) from None
    try:
        return Camera.from_intrinsics(model.width, model.height, model.fx, camera_id=camera_id,
                                      name=name or model.camera_name, source=source or f"camera_info {path.name}")
    except SensorQualityError as exc:
        raise SensorQualityError(f"camera_info file {path}: {exc}") from None


def _check_entry(camera_id: str, entry: Any, where: str) -> None:
    """The id, the keys and exactly one field-of-view source, or a SensorQualityError naming ``where``."""
    if not _ID.match(camera_id):
        raise SensorQualityError(f"{where}: ids are lower case letters, digits and underscores")
    if not isinstance(entry, Mapping):
        raise SensorQualityError(f"{where} must be a mapping of fields")
    unknown = sorted(set(entry) - _KEYS)
    if unknown:
        raise SensorQualityError(f"{where}: unknown field(s) {', '.join(unknown)} (known: {', '.join(sorted(_KEYS))})")
    sources = [k for k in ("hfov_deg", "camera_info") if k in entry]
    if "sensor_width_mm" in entry or "focal_length_mm" in entry:
        sources.append("sensor_width_mm + focal_length_mm")
    if len(sources) != 1:
        raise SensorQualityError(f"{where}: give the field of view by exactly one of hfov_deg, camera_info or "
                                 f"sensor_width_mm + focal_length_mm (got {', '.join(sources) or 'none'})")


def _camera_from_camera_info(entry: Mapping, base: Path, meta: dict[str, str]) -> Camera:
    cam = load_camera_info(base / str(entry["camera_info"]), **meta)
    for key, got in (("image_width_px", cam.width_px), ("image_height_px", cam.height_px)):
        if key in entry and chk.pixels(key, entry[key]) != got:
            raise SensorQualityError(f"{key} {entry[key]} differs from its camera_info ({got})")
    return cam


def _camera_from_fields(entry: Mapping, meta: dict[str, str]) -> Camera:
    for key in ("image_width_px", "image_height_px"):
        if key not in entry:
            raise SensorQualityError(f"missing {key}")
    if "hfov_deg" in entry:
        return Camera(entry["image_width_px"], entry["image_height_px"], entry["hfov_deg"], **meta)
    if "sensor_width_mm" not in entry or "focal_length_mm" not in entry:
        raise SensorQualityError("sensor_width_mm and focal_length_mm go together")
    return Camera.from_sensor(entry["image_width_px"], entry["image_height_px"], entry["sensor_width_mm"],
                              entry["focal_length_mm"], **meta)


def _camera_from_entry(camera_id: str, entry: Any, base: Path, origin: Path) -> Camera:
    where = f"camera '{camera_id}' in {origin}"
    _check_entry(camera_id, entry, where)
    meta = {"camera_id": camera_id, "name": str(entry.get("name", "")), "source": str(entry.get("source", ""))}
    try:
        if "camera_info" in entry:
            return _camera_from_camera_info(entry, base, meta)
        return _camera_from_fields(entry, meta)
    except SensorQualityError as exc:
        raise SensorQualityError(f"{where}: {exc}") from None


def _load_file(path: Path) -> dict[str, Camera]:
    data = _read_yaml(path, "camera database")
    if not isinstance(data, Mapping) or not isinstance(data.get("cameras"), Mapping):
        raise SensorQualityError(f"camera database {path} must have a top-level 'cameras:' mapping")
    extra = sorted(set(data) - {"cameras"})
    if extra:
        raise SensorQualityError(f"camera database {path}: unknown top-level key(s) {', '.join(map(str, extra))}")
    return {str(cid): _camera_from_entry(str(cid), e, path.parent, path) for cid, e in data["cameras"].items()}


@dataclass(frozen=True)
class CameraDatabase:
    cameras: Mapping[str, Camera]
    files: tuple[Path, ...]

    def get(self, camera_id: str) -> Camera:
        try:
            return self.cameras[camera_id]
        except KeyError:
            raise SensorQualityError(
                f"unknown camera '{camera_id}' (known: {', '.join(sorted(self.cameras))})") from None

    def __contains__(self, camera_id: object) -> bool:
        return camera_id in self.cameras


def load_database(user_file: str | Path | None = None) -> CameraDatabase:
    """The shipped cameras, then those of ``user_file`` (which add to or replace them)."""
    builtin = builtin_database_path()
    cams = _load_file(builtin)
    files = [builtin]
    if user_file:
        path = Path(user_file).expanduser()
        cams.update(_load_file(path))
        files.append(path)
    return CameraDatabase(cams, tuple(files))


def resolve_camera(db: CameraDatabase, camera_id: str = "", width_px: float = 0, height_px: float = 0,
                   hfov_deg: float = 0.0, sensor_width_mm: float = 0.0, focal_length_mm: float = 0.0) -> Camera:
    """A database camera by id, or one from explicit specs (0 = not given); never both.

    Explicit specs: image size plus either hfov_deg or sensor_width_mm + focal_length_mm.
    """
    explicit = {"image width": width_px, "image height": height_px, "hfov_deg": hfov_deg,
                "sensor_width_mm": sensor_width_mm, "focal_length_mm": focal_length_mm}
    given = [k for k, v in explicit.items() if v not in (0, 0.0, None)]
    if camera_id:
        if given:
            raise SensorQualityError(f"give a camera id or explicit specs, not both (got '{camera_id}' and "
                                     f"{', '.join(given)})")
        return db.get(camera_id)
    if not given:
        raise SensorQualityError("no camera: give a camera id or the image size and hfov_deg "
                                 "(or sensor_width_mm + focal_length_mm)")
    if not width_px or not height_px:
        raise SensorQualityError("explicit camera specs need both the image width and height in pixels")
    if hfov_deg not in (0, 0.0, None):
        if sensor_width_mm or focal_length_mm:
            raise SensorQualityError("give hfov_deg or sensor_width_mm + focal_length_mm, not both")
        return Camera(width_px, height_px, hfov_deg)
    if not sensor_width_mm or not focal_length_mm:
        raise SensorQualityError("explicit camera specs need hfov_deg, or both sensor_width_mm and focal_length_mm")
    return Camera.from_sensor(width_px, height_px, sensor_width_mm, focal_length_mm)
