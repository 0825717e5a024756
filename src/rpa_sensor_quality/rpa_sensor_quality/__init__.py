"""Sensor-quality services: ground sampling distance, Johnson-criteria probabilities and the operational envelope."""
