"""MAVLink bridge: forwards VPS poses to ArduCopter as VISION_POSITION_ESTIMATE."""
