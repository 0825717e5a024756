# rpa_sensor_quality camera database (format: see rpa_sensor_quality/camera_db.py).
# Extend or override it with your own file: `sensor_quality --db my_cameras.yaml ...`
# or the node parameter camera_db_file.
#
# Field of view conventions. The GSD model (thesis Eqs 4.1-4.4) takes the HORIZONTAL FOV
# and derives the vertical one from the aspect ratio. Vendors often publish a diagonal
# FOV; where a true focal length and sensor width are published, the entry derives the
# horizontal FOV from them instead (HFOV = 2 atan(sensor_width / (2 focal_length))).
cameras:
  dji_mavic_2_pro:
    name: DJI Mavic 2 Pro (Hasselblad L1D-20c, 1-inch CMOS, 20 MP)
    image_width_px: 5472
    image_height_px: 3648
    hfov_deg: 77.0
    source: >-
      DJI Mavic 2 specifications (dji.com/mavic-2/info): image size 5472 x 3648 (3:2),
      "FOV: about 77 deg", 28 mm equivalent. The thesis (Table 4.5) uses 77 deg as the
      horizontal FOV and its GSD values (1.23 / 1.34 mm/px at 5 m) come out with it, so
      this entry does the same. DJI's figure is most likely diagonal: from the 13.2 mm
      sensor width and the 10.26 mm focal length the horizontal FOV would be 65.5 deg.

  dji_phantom_4_pro:
    name: DJI Phantom 4 Pro (1-inch CMOS, 20 MP)
    image_width_px: 5472
    image_height_px: 3648
    sensor_width_mm: 13.2
    focal_length_mm: 8.8
    source: >-
      DJI Phantom 4 Pro specifications (dji.com/phantom-4-pro/info): 1-inch 20 MP sensor,
      image size 5472 x 3648 (3:2), lens "FOV 84 deg 8.8 mm / 24 mm (35 mm format
      equivalent)"; 1-inch sensor width 13.2 mm. HFOV here 73.7 deg (the 84 deg is diagonal).

  rpi_camera_v1_3:
    name: Raspberry Pi Camera Module v1.3 (OmniVision OV5647, 5 MP)
    image_width_px: 2592
    image_height_px: 1944
    hfov_deg: 53.50
    source: >-
      Raspberry Pi camera hardware documentation (raspberrypi.com/documentation/accessories/camera.html):
      still resolution 2592 x 1944, horizontal FOV 53.50 +/- 0.13 deg, vertical 41.41 +/- 0.11 deg,
      focal length 3.60 mm, sensor image area 3.76 x 2.74 mm.

  rpi_camera_v2:
    name: Raspberry Pi Camera Module v2 (Sony IMX219, 8 MP)
    image_width_px: 3280
    image_height_px: 2464
    hfov_deg: 62.2
    source: >-
      Raspberry Pi camera hardware documentation (raspberrypi.com/documentation/accessories/camera.html):
      still resolution 3280 x 2464, horizontal FOV 62.2 deg, vertical 48.8 deg, focal length 3.04 mm,
      sensor image area 3.68 x 2.76 mm.

  rpi_hq_camera_6mm:
    name: Raspberry Pi High Quality Camera (Sony IMX477, 12.3 MP) with the 6 mm CS-mount lens
    image_width_px: 4056
    image_height_px: 3040
    sensor_width_mm: 6.287
    focal_length_mm: 6.0
    source: >-
      Raspberry Pi camera hardware documentation (raspberrypi.com/documentation/accessories/camera.html):
      still resolution 4056 x 3040, sensor image area 6.287 x 4.712 mm; Raspberry Pi 6 mm wide-angle
      CS-mount lens (focal length 6 mm).

  sky_viper_journey:
    name: Sky Viper Journey (SkyRocket Toys), 720p video camera
    image_width_px: 1280
    image_height_px: 720
    camera_info: sky_viper_journey_camera_info.yaml
    source: >-
      The 1280 x 720 camera of the thesis's VPS (chapter 6). The FOV comes from the calibration
      file sky_viper_journey_camera_info.yaml shipped next to this database; the shipped file is
      a NOMINAL pinhole (fx = 900 px), not a measured calibration: replace it with your unit's.
