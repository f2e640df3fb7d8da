# walkintent import map: the RealSense ROS wrapper (realsense2_camera, ROS 1 or ROS 2) with
# align_depth enabled, a joystick (joy node) and the walker's velocity command.
# Copy it next to your bags and edit it: docs/import.md describes every key.
name: realsense-walker
topics:
  colour: /camera/color/image_raw
  depth: /camera/aligned_depth_to_color/image_raw   # already in colour's pixels
  camera_info: /camera/color/camera_info
  joystick: /joy
  velocity: /cmd_vel
depth:
  scale_mm: 1.0          # realsense2_camera publishes 16UC1 depth in millimetres
  registration: aligned
camera:
  fps: 30                # nominal rate (a multiple of 15); drops are found by stamp
  # size: [320, 240]     # resize (intrinsics scaled), keeping the camera's aspect ratio;
                         # the networks see 224 px or less, and a 640x480 trial of 60 s
                         # holds 2.8 GB of frames in memory while it is imported
labels:
  joy:
    forward_axis: 1      # left stick up/down
    turn_axis: 0         # left stick left/right (positive = left)
    walk_threshold: 0.5
    turn_threshold: 0.5
    dead_zone: 0.1
  vel:
    linear_threshold: 0.05   # m/s
    angular_threshold: 0.15  # rad/s
trials:
  # One bag per trial; metadata from the file name, e.g. P03_right_wide_0.7_indoor.bag; a name
  # like P101_T01.bag gives the participant only: the circuit and speed then come from a trials
  # CSV (trials.csv: source,participant,turn,radius,speed_mps) or trials.defaults
  pattern: '^P(?P<participant>\d+)_(?:(?P<turn>right|left)_(?P<radius>wide|tight)_(?P<speed_mps>[0-9.]+)(_(?P<light>\w+))?|T\d+)'
