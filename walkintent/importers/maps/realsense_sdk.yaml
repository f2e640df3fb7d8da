# walkintent import map: a RealSense SDK recording (.bag written by realsense-viewer or
# rs2::recorder). The SDK stores the depth units, so no scale is needed; it records no
# joystick or velocity, so labels come from a CSV beside each bag (docs/import.md).
# Depth is not aligned to colour: give the depth-to-colour extrinsics (from
# `rs-enumerate-devices -c`) as depth.rotation / depth.translation_m and set
# registration: extrinsics, or record colour and depth at the same resolution and accept
# the misalignment by keeping registration: aligned.
name: realsense-sdk
topics:
  colour: /device_0/sensor_1/Color_0/image/data
  depth: /device_0/sensor_0/Depth_0/image/data
  camera_info: /device_0/sensor_1/Color_0/info/camera_info
  depth_camera_info: /device_0/sensor_0/Depth_0/info/camera_info
  depth_units: /device_0/sensor_0/option/Depth Units/value
depth:
  registration: aligned
camera:
  fps: 30
labels:
  file: '{stem}_labels.csv'   # time_s, joy, vel (seconds after the first colour frame)
trials:
  pattern: '^P(?P<participant>\d+)_(?:(?P<turn>right|left)_(?P<radius>wide|tight)_(?P<speed_mps>[0-9.]+)(_(?P<light>\w+))?|T\d+)'
