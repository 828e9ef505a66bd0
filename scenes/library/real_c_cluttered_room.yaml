name: real_c_cluttered_room
schema: tracktwin/scene@1
description: 'Real scenario (c): a cluttered 5 x 5 m room'
floor:
  size: [5.4, 5.4]
  color: [0.55, 0.55, 0.55]
walls:
- start: [-2.575, -2.575]
  end: [2.575, -2.575]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [2.575, -2.575]
  end: [2.575, 2.575]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [2.575, 2.575]
  end: [-2.575, 2.575]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [-2.575, 2.575]
  end: [-2.575, -2.575]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
obstacles:
- center: [-1.6, 1.9]
  size: [1.6, 0.8, 0.75]
  shape: box
  yaw: 0.0
  color: [0.55, 0.38, 0.22]
- center: [-1.6, 1.2]
  size: [0.45, 0.45, 0.9]
  shape: box
  yaw: 0.2
  color: [0.25, 0.35, 0.6]
- center: [2.1, 1.5]
  size: [0.5, 1.8, 1.9]
  shape: box
  yaw: 0.0
  color: [0.5, 0.5, 0.52]
- center: [1.6, -1.9]
  size: [1.8, 0.9, 0.45]
  shape: box
  yaw: 0.0
  color: [0.25, 0.35, 0.6]
- center: [0.3, 0.4]
  size: [0.4, 0.3, 0.35]
  shape: box
  yaw: 0.7
  color: [0.7, 0.55, 0.35]
- center: [-0.8, -0.6]
  size: [0.35, 0.5, 0.3]
  shape: box
  yaw: -0.4
  color: [0.7, 0.55, 0.35]
- center: [0.9, -0.5]
  radius: 0.18
  height: 0.5
  shape: cylinder
  color: [0.4, 0.5, 0.6]
- center: [-2.1, -1.9]
  radius: 0.25
  height: 1.0
  shape: cylinder
  color: [0.2, 0.5, 0.25]
- center: [0.0, 2.1]
  size: [0.9, 0.4, 0.5]
  shape: box
  yaw: 0.0
  color: [0.55, 0.38, 0.22]
persons: []
robot_start: {x: -1.9, y: 0.3, yaw: 0.0}
generator: ''
seed: null
