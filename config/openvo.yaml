# openvo node parameters (ROS 2 parameter-file format).
# Use: openvo node --ros-args --params-file config/openvo.yaml
# `openvo params` lists every parameter with its default and meaning.
/**:
  ros__parameters:
    odom_frame: odom
    base_frame: base_link
    camera_frame: camera_optical_frame
    publish_tf: true
    invert_tf: false
    publish_camera_tf: true
    input_qos: sensor_data      # sensor_data (live cameras) | reliable (bags, every frame)
    estimator: window           # window (keyframe window + the network's steps) | geometric (the window, weight-free) | network-only (ablation)
    platform: car               # car (70 m/s) | robot (3 m/s) | handheld (5 m/s): faster steps are limited to it and reported
    weights: ""                 # a burnpack from `openvo train` (its .json beside it); "": shipped
    use_depth: false
    keyframe_interval_s: -1.0   # seconds between keyframes; negative: the estimator's (window 0, network-only 0.2)
    max_gap_s: 1.0
    backward_reset_s: 1.0
    path_max_length: 10000
    diagnostics_period_s: 1.0
    camera:
      mount_source: parameters  # parameters (below) | tf (base_frame -> the images' frame, e.g. from robot_state_publisher)
      height: 1.65              # metres above the ground: the metric-scale prior
      height_sigma: 0.05        # its standard deviation, metres: carried by the pose covariance
      x: 0.0
      y: 0.0
      roll_deg: 0.0
      pitch_deg: 0.0
      yaw_deg: 0.0              # left positive (the window measures it on a wheeled platform); 50-130: sideways, no network steps
      hfov_deg: 0.0             # 0: use CameraInfo or estimate
      fx: 0.0
      self_calibration_frames: 150  # first frames to estimate the focal length over, then on later turns (0: default 80 deg FoV)
