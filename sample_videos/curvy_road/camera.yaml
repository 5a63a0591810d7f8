model: OPENCV
width: 640
height: 360
fx: 395.167
fy: 395.167
cx: 319.5
cy: 179.5
distortion: [-0.12, 0.02, 0.0, 0.0]
mount:
  position_m: [1.95, 0.1, 1.36]
  rpy_deg: [-0.3, 2.5, 0.6]
gps_antenna_m: [1.3, 0.0, 1.44]
hood_mask_rows: 0
