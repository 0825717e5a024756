# cnn_node parameters (./rpa run rpa_cnn cnn_node --ros-args --params-file this.yaml).
# Service: /cnn_node/classify (rpa_interfaces/Classify). Topic mode: image_in -> classification
# (vision_msgs/Classification), vision_info (latched), overlay (only while subscribed).
/**/cnn_node:                 # any namespace (a bare "cnn_node:" key applies only to /cnn_node)
  ros__parameters:
    # The model exported by `train` (.onnx for onnxruntime, .ts for torch); its metadata
    # (model.json, or the same stem + .json) must lie beside it. Empty or unloadable: the
    # node still starts, answers success=false "no model loaded: ..." and reports ERROR;
    # setting model_path later (ros2 param set) loads it. Once a model is loaded, a model_path
    # that cannot be loaded is refused with the reason and the loaded model keeps serving.
    model_path: ""
    backend: onnxruntime        # onnxruntime | torch
    threads: 1                  # inference threads (1 keeps latency steady on a busy CPU)
    top_k: 1                    # classes per result; a request's top_k > 0 overrides it
    class_labels_path: ""       # optional: one label per line (class-id order) replacing the metadata's names
    topic_mode: true            # subscribe image_in, publish classification / vision_info / overlay
    rate_hz: 30.0               # topic mode: at most this many classifications per second (0 = no cap)
    health_no_frames_s: 3.0     # topic mode: /diagnostics ERROR when no image arrived for this long
    min_input_px: 8             # images / regions narrower or lower than this are refused (too_small)
    request_queue_depth: 1000   # ~/classify requests that may wait (ROS 2's default 10 loses requests in a burst)
