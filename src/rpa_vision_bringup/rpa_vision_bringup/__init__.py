"""Bring-up of the rpa-vision suite: configuration, process runner, simulated flight, recording and post-flight analysis, deployment."""
