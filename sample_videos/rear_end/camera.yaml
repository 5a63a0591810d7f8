model: OPENCV
width: 640
height: 360
fx: 532.569
fy: 532.569
cx: 319.5
cy: 179.5
distortion: [0.0, 0.0, 0.0, 0.0]
mount:
  position_m: [1.6, -0.02, 1.22]
  rpy_deg: [0.4, 4.5, -0.8]
gps_antenna_m: [0.9, 0.0, 1.5]
hood_mask_rows: 0
