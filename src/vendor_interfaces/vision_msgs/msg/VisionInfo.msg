# Vendored from ros-perception/vision_msgs 4.x (branch ros2), vision_msgs/msg/VisionInfo.msg.
# Copyright (c) Adam Allevato and the vision_msgs contributors; Apache License 2.0.
# The fields below are upstream's, unchanged (the RIHS01 type hash depends on them only).
#
# Meta-information about a vision pipeline, like CameraInfo for a camera: it stays
# (nearly) constant, so it is published on its own topic rather than with each result.

# Used for sequencing
std_msgs/Header header

# Name of the vision pipeline, meaningful to a user.
string method

# Where the metadata database (class id -> meaning) is stored; the format is up to the pipeline.
string database_location

# Version of that database; incremented whenever its contents change.
int32 database_version
