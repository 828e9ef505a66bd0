name: real_d_dynamic_arena
schema: tracktwin/scene@1
description: 'Real scenario (d): 4 x 4 m arena, two boxes (moved between runs), one person walking across'
floor:
  size: [4.4, 4.4]
  color: [0.55, 0.55, 0.55]
walls:
- start: [-2.075, -2.075]
  end: [2.075, -2.075]
  thickness: 0.15
  height: 0.8
  color: [0.8, 0.8, 0.78]
- start: [2.075, -2.075]
  end: [2.075, 2.075]
  thickness: 0.15
  height: 0.8
  color: [0.8, 0.8, 0.78]
- start: [2.075, 2.075]
  end: [-2.075, 2.075]
  thickness: 0.15
  height: 0.8
  color: [0.8, 0.8, 0.78]
- start: [-2.075, 2.075]
  end: [-2.075, -2.075]
  thickness: 0.15
  height: 0.8
  color: [0.8, 0.8, 0.78]
obstacles:
- center: [0.0, 0.8]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 0.0
  color: [0.7, 0.55, 0.35]
- center: [0.6, -0.9]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 0.0
  color: [0.7, 0.55, 0.35]
persons:
- start: [1.3, -1.6]
  motion: waypoints
  waypoints:
  - [1.3, 1.6]
  loop: true
  speed: 1.0
  height: 1.7
  color: [0.75, 0.55, 0.45]
  yields: false
robot_start: {x: -1.5, y: 0.0, yaw: 0.0}
generator: ''
seed: null
