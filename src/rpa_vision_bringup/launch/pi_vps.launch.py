"""ros2 launch rpa_vision_bringup <this file> [namespace:=uav1] [dds_profile:=FILE]

Starts the processes of ../config/<this name>.yaml, read when launched: the bring-up YAML is
the one source (rpa_vision_bringup.launch_file). Every launch file here is this same text.
"""

from rpa_vision_bringup.launch_file import describe


def generate_launch_description():
    return describe(__file__)
