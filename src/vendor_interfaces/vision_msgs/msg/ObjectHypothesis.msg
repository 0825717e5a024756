# Vendored from ros-perception/vision_msgs 4.x (branch ros2), vision_msgs/msg/ObjectHypothesis.msg.
# Copyright (c) Adam Allevato and the vision_msgs contributors; Apache License 2.0.
# The fields below are upstream's, unchanged (the RIHS01 type hash depends on them only).
#
# One class hypothesis without a pose: the class id and its score.

# Id of the object class (look it up in the database named by VisionInfo).
string class_id

# Probability or confidence, by convention in [0, 1].
float64 score
