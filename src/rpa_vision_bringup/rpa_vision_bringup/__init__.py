"""Bring-up of the rpa-vision suite.

Configuration, process runner, simulated flight, recording and post-flight analysis, deployment.
"""
