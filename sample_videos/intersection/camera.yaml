model: OPENCV
width: 640
height: 360
fx: 457.007
fy: 457.007
cx: 319.5
cy: 179.5
distortion: [0.0, 0.0, 0.0, 0.0]
mount:
  position_m: [1.85, 0.05, 1.3]
  rpy_deg: [0.0, 3.0, 0.0]
gps_antenna_m: [1.1, 0.0, 1.47]
hood_mask_rows: 34
