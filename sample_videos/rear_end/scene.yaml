name: rear_end
video: video.mp4
gps: gps.nmea
camera: camera.yaml
video_start_utc: '2023-10-03T16:47:52.730Z'
origin: {lat: 45.757813, lon: 4.832011, alt: 223.0}
ego: {name: ego, preset: sedan}
vehicles:
- {name: lead, preset: suv, trajectory: vehicles/lead.csv}
- {name: oncoming_waiting, preset: van, trajectory: vehicles/oncoming_waiting.csv}
- {name: oncoming_2, preset: sedan, trajectory: vehicles/oncoming_2.csv}
- {name: cross_1, preset: sedan, trajectory: vehicles/cross_1.csv}
- {name: cross_2, preset: suv, trajectory: vehicles/cross_2.csv}
- {name: cross_3, preset: sedan, trajectory: vehicles/cross_3.csv}
obstacles:
- name: light_0
  position: [50.127, 17.749, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_1
  position: [22.367, 4.805, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_2
  position: [-4.597, -7.769, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_12
  position: [42.23, 27.969, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_13
  position: [14.84, 15.197, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_14
  position: [-12.626, 2.39, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_24
  position: [89.788, 36.244, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_25
  position: [120.219, 50.434, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_35
  position: [83.486, 47.208, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: light_36
  position: [114.213, 61.536, 0.0]
  size: [0.16, 0.16, 7.0]
  shape: cylinder
  yaw_deg: 0.0
- name: parked_64
  position: [-5.925, -6.568, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 25.0
- name: parked_65
  position: [0.194, -3.714, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 25.0
- name: parked_66
  position: [6.444, -0.8, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 25.0
- name: parked_67
  position: [12.503, 2.026, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 25.0
- name: parked_68
  position: [19.718, 5.39, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 25.0
- name: parked_69
  position: [25.69, 8.175, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 25.0
- name: parked_70
  position: [38.795, 14.286, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 25.0
- name: parked_71
  position: [103.731, 44.566, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 25.0
- name: parked_72
  position: [117.523, 50.997, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 25.0
- name: parked_127
  position: [-3.925, 4.627, 0.0]
  size: [5.3, 2.0, 2.2]
  shape: box
  yaw_deg: 205.0
- name: parked_128
  position: [3.373, 8.03, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 205.0
- name: parked_129
  position: [10.761, 11.475, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 205.0
- name: parked_130
  position: [16.141, 13.983, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 205.0
- name: parked_131
  position: [28.425, 19.712, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 205.0
- name: parked_132
  position: [97.944, 52.129, 0.0]
  size: [4.8, 1.95, 1.75]
  shape: box
  yaw_deg: 205.0
- name: parked_133
  position: [117.254, 61.133, 0.0]
  size: [4.7, 1.82, 1.45]
  shape: box
  yaw_deg: 205.0
- name: signal_161
  position: [64.371, 24.281, 0.0]
  size: [0.14, 0.14, 3.6]
  shape: cylinder
  yaw_deg: 0.0
- name: signal_162
  position: [67.299, 39.77, 0.0]
  size: [0.14, 0.14, 3.6]
  shape: cylinder
  yaw_deg: 0.0
- name: signal_163
  position: [58.961, 35.882, 0.0]
  size: [0.14, 0.14, 3.6]
  shape: cylinder
  yaw_deg: 0.0
- name: signal_164
  position: [72.709, 28.169, 0.0]
  size: [0.14, 0.14, 3.6]
  shape: cylinder
  yaw_deg: 0.0
