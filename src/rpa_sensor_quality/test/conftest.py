"""Shared by the sensor_quality_node tests (test_sq_node.py, test_faults_sq_node.py): service clients and
requests with working defaults. Fixtures, because pytest's importlib mode keeps test modules from importing
each other."""

from __future__ import annotations

import pytest


def _clients(node, prefix: str = "/sensor_quality"):
    from rpa_interfaces.srv import SensorQualityEnvelope, SensorQualityPoint, SensorQualitySize

    clients = {
        "envelope": node.create_client(SensorQualityEnvelope, f"{prefix}/envelope"),
        "point": node.create_client(SensorQualityPoint, f"{prefix}/point"),
        "size": node.create_client(SensorQualitySize, f"{prefix}/size"),
    }
    for name, c in clients.items():
        assert c.wait_for_service(timeout_sec=30.0), f"{prefix}/{name} never appeared"
    return clients


def _request(srv_name: str, defaults: dict, overrides: dict):
    import rpa_interfaces.srv

    req = getattr(rpa_interfaces.srv, srv_name).Request(**defaults)
    for k, v in overrides.items():
        setattr(req, k, v)
    return req


def _envelope_request(**kw):
    return _request("SensorQualityEnvelope", {
        "camera_id": "dji_mavic_2_pro", "target_height_m": 0.078, "target_width_m": 0.031, "altitude_min_m": 1.0,
        "altitude_max_m": 60.0, "altitude_steps": 30, "ground_range_min_m": 0.0, "ground_range_max_m": 40.0,
        "ground_range_steps": 20, "required_probability": 0.5}, kw)


def _point_request(**kw):
    return _request("SensorQualityPoint", {"camera_id": "dji_mavic_2_pro", "target_height_m": 0.078,
                                           "target_width_m": 0.031, "altitude_m": 10.0, "ground_range_m": 5.0}, kw)


def _size_request(**kw):
    return _request("SensorQualitySize", {"camera_id": "dji_mavic_2_pro", "altitude_m": 5.0, "bbox_width_px": 64.0,
                                          "bbox_height_px": 23.0}, kw)


@pytest.fixture(scope="session")
def sq_clients():
    """``sq_clients(node, prefix="/sensor_quality")``: the node's three service clients, each waited for."""
    return _clients


@pytest.fixture(scope="session")
def envelope_request():
    """``envelope_request(**fields)``: a SensorQualityEnvelope request (Mavic 2 Pro, a sandpiper, 30 x 20 grid)."""
    return _envelope_request


@pytest.fixture(scope="session")
def point_request():
    """``point_request(**fields)``: a SensorQualityPoint request (Mavic 2 Pro, a sandpiper, 10 m up, 5 m out)."""
    return _point_request


@pytest.fixture(scope="session")
def size_request():
    """``size_request(**fields)``: a SensorQualitySize request (Mavic 2 Pro, 5 m up, a 64 x 23 px box)."""
    return _size_request
