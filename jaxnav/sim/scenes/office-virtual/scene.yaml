name: office-virtual
map: map.yaml
wall_height: 2.5
start:
- 3.0
- 3.5
- 0.16
start_jitter: 0.25
visuals:
  textured: false
  lighting: 0.0
  camera_noise: 0.0
navigation:
  allow_unknown: false
  inscribed_radius: 0.105
  inflation_radius: 0.55
  cost_scaling_factor: 10.0
  lethal_threshold: 100
  unknown_is_lethal: false
  track_unknown_space: true
  inflate_unknown: false
  unknown_speck_area: 0.1
tasks:
- template: goto
  prompt: Go to {0}.
  exclude:
  - start
- template: sequence
  prompt: Go to {0}, then go to {1}.
  exclude:
  - start
objects:
- name: fridge
  kind: box
  center:
  - 0.45
  - 7.5
  height: 1.8
  color:
  - 235
  - 235
  - 240
  size:
  - 0.7
  - 0.7
  static: true
  presence: 1.0
  jitter: 0.0
  role: ''
- name: rack
  kind: box
  center:
  - 1.5
  - 7.7
  height: 1.5
  color:
  - 120
  - 120
  - 130
  size:
  - 1.1
  - 0.4
  static: true
  presence: 1.0
  jitter: 0.0
  role: ''
- name: shelf
  kind: box
  center:
  - 3.0
  - 0.3
  height: 1.2
  color:
  - 140
  - 90
  - 50
  size:
  - 2.0
  - 0.4
  static: true
  presence: 1.0
  jitter: 0.0
  role: ''
- name: door
  kind: box
  center:
  - 6.05
  - 4.0
  height: 2.0
  color:
  - 150
  - 100
  - 60
  size:
  - 0.1
  - 1.0
  static: false
  presence: 0.5
  jitter: 0.0
  role: door
  only_in_its_tasks: true
- name: pink cone
  kind: cylinder
  center:
  - 7.55
  - 4.3
  height: 0.45
  color:
  - 255
  - 105
  - 180
  radius: 0.15
  static: false
  presence: 0.5
  jitter: 0.1
  role: pink_cone
waypoints:
- name: fridge
  description: position facing the fridge and rack
  pose:
  - 1.3
  - 6.6
  - 1.9198621771937625
  label: the fridge
- name: outside
  description: position outside the lab facing the hallway
  pose:
  - 6.7
  - 4.0
  - 0.0
  label: the hall outside the lab
