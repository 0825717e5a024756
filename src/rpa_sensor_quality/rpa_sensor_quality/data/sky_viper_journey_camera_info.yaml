# Sky Viper Journey (SkyRocket Toys), 1280 x 720 video camera, camera_info as
# camera_calibration_parsers writes it. rpa_sensor_quality reads the field of view from it:
# HFOV = 2 atan(image_width / (2 fx)) = 2 atan(640 / 900) = 70.83 deg.
#
# NOMINAL, NOT A MEASURED CALIBRATION. No calibration of a real unit was available when
# this file was written: fx = fy = 900 px is the nominal 1280 x 720 pinhole the suite's
# synthetic camera uses, with the principal point at the centre and no distortion.
# Replace this file (or point a user camera database at your own file) with the
# calibration of your unit, e.g. the YAML the rpa_camera calibration tool (`calibrate_camera`) writes.
image_width: 1280
image_height: 720
camera_name: sky_viper_journey
camera_matrix:
  rows: 3
  cols: 3
  data: [900.0, 0.0, 639.5, 0.0, 900.0, 359.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [900.0, 0.0, 639.5, 0.0, 0.0, 900.0, 359.5, 0.0, 0.0, 0.0, 1.0, 0.0]
