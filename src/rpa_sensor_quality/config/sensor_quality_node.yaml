# Parameters of sensor_quality_node (node name: sensor_quality). Use with
#   sensor_quality_node --ros-args --params-file sensor_quality_node.yaml
/**/sensor_quality:           # any namespace (a bare "sensor_quality:" key applies only to /sensor_quality)
  ros__parameters:
    camera_db_file: ""          # your camera database YAML, extending the shipped one ("" = shipped only)
    max_grid_points: 4000000    # largest tasks x altitudes x ground ranges one envelope request may ask for
    max_tasks: 32               # most tasks (or custom n50 thresholds) one request may ask for
