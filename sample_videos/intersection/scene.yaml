name: intersection
video: video.mp4
gps: gps.nmea
camera: camera.yaml
video_start_utc: '2024-05-14T09:31:17.420Z'
origin: {lat: 48.137154, lon: 11.576124, alt: 563.0}
ego: {name: ego, preset: sedan}
vehicles:
- {name: crossing_suv, preset: suv, trajectory: vehicles/crossing_suv.csv}
- {name: lead, preset: sedan, trajectory: vehicles/lead.csv}
- {name: oncoming_1, preset: van, trajectory: vehicles/oncoming_1.csv}
- {name: oncoming_2, preset: sedan, trajectory: vehicles/oncoming_2.csv}
- {name: cross_traffic, preset: sedan, trajectory: vehicles/cross_traffic.csv}
obstacles:
- name: light_0
  position: [6.3, 91.125, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_1
  position: [6.3, 65.028, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_2
  position: [6.3, 38.986, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_3
  position: [6.3, 12.529, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_4
  position: [6.3, -20.396, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_13
  position: [-6.3, 94.572, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_14
  position: [-6.3, 64.848, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_15
  position: [-6.3, 34.25, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_16
  position: [-6.3, 5.112, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_26
  position: [6.3, 136.887, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_34
  position: [-6.3, 134.175, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: parked_70
  position: [4.65, -13.54, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 90.0
- name: parked_71
  position: [4.65, -6.778, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 90.0
- name: parked_72
  position: [4.65, 1.381, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 90.0
- name: parked_73
  position: [4.65, 7.661, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 90.0
- name: parked_74
  position: [4.65, 13.909, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 90.0
- name: parked_75
  position: [4.65, 20.266, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 90.0
- name: parked_76
  position: [4.65, 27.454, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 90.0
- name: parked_77
  position: [4.65, 35.346, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 90.0
- name: parked_78
  position: [4.65, 49.516, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 90.0
- name: parked_79
  position: [4.65, 55.706, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 90.0
- name: parked_80
  position: [4.65, 63.588, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 90.0
- name: parked_81
  position: [4.65, 71.15, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 90.0
- name: parked_82
  position: [4.65, 79.62, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 90.0
- name: parked_83
  position: [4.65, 86.156, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 90.0
- name: parked_84
  position: [4.65, 141.109, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 90.0
- name: parked_138
  position: [-4.65, -20.114, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 270.0
- name: parked_139
  position: [-4.65, -13.965, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 270.0
- name: parked_140
  position: [-4.65, -7.183, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 270.0
- name: parked_141
  position: [-4.65, 20.789, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 270.0
- name: parked_142
  position: [-4.65, 27.364, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 270.0
- name: parked_143
  position: [-4.65, 35.214, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 270.0
- name: parked_144
  position: [-4.65, 42.986, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 270.0
- name: parked_145
  position: [-4.65, 55.289, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 270.0
- name: parked_146
  position: [-4.65, 62.291, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 270.0
- name: parked_147
  position: [-4.65, 88.798, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 270.0
- name: parked_148
  position: [-4.65, 139.374, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 270.0
- name: signal_164
  position: [6.4, 109.513, 0.0]
  size: [0.14, 0.14, 3.6]
  shape: cylinder
  yaw_deg: 0.0
- name: signal_165
  position: [-6.4, 118.713, 0.0]
  size: [0.14, 0.14, 3.6]
  shape: cylinder
  yaw_deg: 0.0
- name: signal_166
  position: [-6.4, 109.513, 0.0]
  size: [0.14, 0.14, 3.6]
  shape: cylinder
  yaw_deg: 0.0
- name: signal_167
  position: [6.4, 118.713, 0.0]
  size: [0.14, 0.14, 3.6]
  shape: cylinder
  yaw_deg: 0.0
