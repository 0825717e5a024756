"""The camera side of rpa-vision.

Image codec, camera model and camera_info YAML, camera sources and ``camera_node``, calibration
(``calibrate_camera``) and the synthetic renderer with ground truth. The renderer lives here rather than
in a package of its own because ``camera_node``'s simulated source is one of its camera sources, and
calibration's synthetic views come from it: a separate ``rpa_sim`` would be a dependency of this
package anyway, and nothing else would depend on it alone.
"""
