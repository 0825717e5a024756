# Vendored from ros-perception/vision_msgs 4.x (branch ros2), vision_msgs/msg/Classification.msg.
# Copyright (c) Adam Allevato and the vision_msgs contributors; Apache License 2.0.
# The fields below are upstream's, unchanged (the RIHS01 type hash depends on them only).
#
# A classification result without position information. The header matches the
# header of the source data (e.g. the image), which is not part of the message.

std_msgs/Header header

# Class probabilities; need not cover every class (e.g. only the top k).
ObjectHypothesis[] results
