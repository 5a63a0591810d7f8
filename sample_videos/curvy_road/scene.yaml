name: curvy_road
video: video.mp4
gps: gps.nmea
camera: camera.yaml
video_start_utc: '2024-08-22T13:05:41.150Z'
origin: {lat: 47.993512, lon: 8.157034, alt: 884.0}
ego: {name: ego, preset: sedan}
vehicles:
- {name: slow_car, preset: sedan, trajectory: vehicles/slow_car.csv}
- {name: van_ahead, preset: van, trajectory: vehicles/van_ahead.csv}
- {name: oncoming_1, preset: suv, trajectory: vehicles/oncoming_1.csv}
- {name: oncoming_2, preset: sedan, trajectory: vehicles/oncoming_2.csv}
- {name: oncoming_3, preset: sedan, trajectory: vehicles/oncoming_3.csv}
obstacles:
- name: post_20
  position: [69.841, -9.81, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_21
  position: [65.389, -26.424, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_22
  position: [118.137, -22.751, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_23
  position: [113.685, -39.365, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_24
  position: [166.406, -35.673, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_25
  position: [162.015, -52.303, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_26
  position: [214.206, -45.871, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_27
  position: [211.953, -62.923, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_28
  position: [262.243, -46.962, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_29
  position: [263.694, -64.101, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_30
  position: [310.77, -39.554, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_31
  position: [313.98, -56.451, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_32
  position: [359.896, -30.201, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: post_33
  position: [363.089, -47.102, 0.0]
  size: [0.1, 0.1, 1.0]
  shape: cylinder
  yaw_deg: 0.0
- name: power_pole_69
  position: [80.639, -8.148, 0.0]
  size: [0.26, 0.26, 9.0]
  shape: cylinder
  yaw_deg: 0.0
- name: power_pole_70
  position: [124.105, -19.795, 0.0]
  size: [0.26, 0.26, 9.0]
  shape: cylinder
  yaw_deg: 0.0
- name: power_pole_71
  position: [167.53, -31.418, 0.0]
  size: [0.26, 0.26, 9.0]
  shape: cylinder
  yaw_deg: 0.0
- name: power_pole_72
  position: [210.101, -40.84, 0.0]
  size: [0.26, 0.26, 9.0]
  shape: cylinder
  yaw_deg: 0.0
- name: power_pole_73
  position: [252.437, -43.182, 0.0]
  size: [0.26, 0.26, 9.0]
  shape: cylinder
  yaw_deg: 0.0
- name: power_pole_74
  position: [295.352, -37.935, 0.0]
  size: [0.26, 0.26, 9.0]
  shape: cylinder
  yaw_deg: 0.0
- name: power_pole_75
  position: [339.413, -29.62, 0.0]
  size: [0.26, 0.26, 9.0]
  shape: cylinder
  yaw_deg: 0.0
- name: power_pole_76
  position: [384.138, -21.489, 0.0]
  size: [0.26, 0.26, 9.0]
  shape: cylinder
  yaw_deg: 0.0
