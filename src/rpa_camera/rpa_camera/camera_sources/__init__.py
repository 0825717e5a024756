"""Camera ingest, without ROS: one ``source`` string picks where frames come from.

=================================  ====================================================
``source``                         source
=================================  ====================================================
a registered name, e.g. ``sim``    a source another package registers (:mod:`.registry`;
                                   ``sim``: rpa_sim's simulated camera, where installed)
``0``, ``2``, ``/dev/video0``      a V4L2 camera (:class:`DeviceSource`)
``rtsp://...``, ``http(s)://...``  a network stream (:class:`StreamSource`)
a folder                           its images in natural order (:class:`ImageFolderSource`)
a file                             a video file (:class:`VideoFileSource`)
``bag://PATH[?topic=NAME]``        a recorded bag's images, original stamps (:class:`BagSource`)
=================================  ====================================================

Every source hands out :class:`Frame` objects (image in the requested size and
encoding, capture time in ns) from ``next_frame(timeout_s)``, keeps
:class:`SourceStats` (frames, drops, reconnects, read failures, last error), and
reports noteworthy events through an ``on_event(level, message)`` callback::

    from rpa_camera.camera_sources import SourceConfig, open_source

    with open_source(SourceConfig("tree.avi", fps=15, loop=False, encoding="mono8")) as cam:
        while (frame := cam.next_frame()) is not None:
            ...
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rpa_camera.camera_sources.bag import SCHEME as BAG_SCHEME
from rpa_camera.camera_sources.bag import BagSource, parse_bag_url
from rpa_camera.camera_sources.base import (
    CameraSource,
    EndOfStream,
    EventSink,
    Frame,
    OutputFormat,
    Pacer,
    SourceStats,
    log_event,
    native_encoding,
)
from rpa_camera.camera_sources.live import (
    STREAM_SCHEMES,
    Backoff,
    DeviceSource,
    LiveSource,
    StreamSource,
    is_stream_url,
    parse_device,
)
from rpa_camera.camera_sources.paced import IMAGE_EXTENSIONS, ImageFolderSource, VideoFileSource, natural_key
from rpa_camera.camera_sources.registry import RegisteredSource, load_source, registered_sources
from rpa_camera.errors import CameraSourceError

__all__ = [
    "IMAGE_EXTENSIONS",
    "STREAM_SCHEMES",
    "Backoff",
    "BagSource",
    "CameraSource",
    "DeviceSource",
    "EndOfStream",
    "EventSink",
    "Frame",
    "ImageFolderSource",
    "LiveSource",
    "OutputFormat",
    "Pacer",
    "RegisteredSource",
    "SourceConfig",
    "SourceStats",
    "StreamSource",
    "VideoFileSource",
    "is_stream_url",
    "load_source",
    "log_event",
    "native_encoding",
    "natural_key",
    "open_source",
    "registered_sources",
    "source_kind",
]


@dataclass
class SourceConfig:
    source: str = "sim"
    fps: float = 30.0
    """Frame rate. 0: the source's own rate (a file's header rate, a device's or stream's pace)."""
    width: int = 0
    height: int = 0
    encoding: str = "bgr8"
    loop: bool = True
    reconnect_initial_s: float = 0.5
    reconnect_max_s: float = 10.0
    stream_timeout_s: float = 5.0
    options: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for a registered source (``source:=sim``: rpa_sim's ``SimSource``)."""


def _registered_names(registered: dict[str, RegisteredSource]) -> str:
    return f"registered: {', '.join(sorted(registered))}" if registered else "none is registered"


def source_kind(source: str | int, registered: dict[str, RegisteredSource] | None = None) -> str:
    """A registered source's name (e.g. ``sim``), ``device``, ``stream``, ``bag``, ``folder`` or ``file``;
    raises CameraSourceError for a path that does not exist. ``registered``: default
    :func:`registered_sources`."""
    s = str(source).strip()
    if not s:
        raise CameraSourceError("no camera source given (sim, a device, a stream URL, a video file or a folder)")
    registered = registered_sources() if registered is None else registered
    if s.lower() in registered:
        return s.lower()
    if s.lower() == "sim":
        raise CameraSourceError("camera source 'sim' is not installed: no package registers it "
                                f"({_registered_names(registered)}; the simulated camera comes with rpa_sim)")
    if parse_device(source) is not None:
        return "device"
    if is_stream_url(s):
        return "stream"
    if s.startswith(BAG_SCHEME):
        return "bag"
    if "://" in s and not s.startswith("file://"):
        raise CameraSourceError(f"unsupported URL scheme in {s!r} (streams: {', '.join(STREAM_SCHEMES)})")
    p = Path(s.removeprefix("file://")).expanduser()
    if p.is_dir():
        return "folder"
    if p.is_file():
        return "file"
    raise CameraSourceError(f"camera source not found: {s} (not a registered source ({_registered_names(registered)}), "
                            "a device, a stream URL, an existing video file or an existing folder)")


def open_source(cfg: SourceConfig, on_event: EventSink | None = None,
                registered: dict[str, RegisteredSource] | None = None) -> CameraSource:
    """Build and open the source ``cfg.source`` names (``registered``: default :func:`registered_sources`).
    Raises :class:`CameraSourceError` (one line, naming what is wrong) when it cannot be opened."""
    registered = registered_sources() if registered is None else registered
    kind = source_kind(cfg.source, registered)
    out = OutputFormat(cfg.width, cfg.height, cfg.encoding)
    live = {"reconnect_initial_s": cfg.reconnect_initial_s, "reconnect_max_s": cfg.reconnect_max_s}
    path = str(cfg.source).strip().removeprefix("file://")
    src: CameraSource
    if kind in registered:
        src = load_source(registered[kind])(fps=cfg.fps, output=out, on_event=on_event, **cfg.options)
    elif kind == "device":
        src = DeviceSource(cfg.source, cfg.fps, out, on_event, **live)
    elif kind == "stream":
        src = StreamSource(path, cfg.fps, out, on_event, timeout_s=cfg.stream_timeout_s, **live)
    elif kind == "bag":
        bag, topic = parse_bag_url(path)
        src = BagSource(bag, cfg.fps, topic, out, on_event)
    elif kind == "folder":
        src = ImageFolderSource(Path(path).expanduser(), cfg.fps, cfg.loop, out, on_event)
    else:
        src = VideoFileSource(Path(path).expanduser(), cfg.fps, cfg.loop, out, on_event)
    return src.open()
