name: env1_open
schema: tracktwin/scene@1
description: 'Paper env 1: a 10 x 10 m walled world with few obstacles'
floor:
  size: [10.4, 10.4]
  color: [0.55, 0.55, 0.55]
walls:
- start: [-5.075, -5.075]
  end: [5.075, -5.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [5.075, -5.075]
  end: [5.075, 5.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [5.075, 5.075]
  end: [-5.075, 5.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [-5.075, 5.075]
  end: [-5.075, -5.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
obstacles:
- center: [2.5, 1.0]
  size: [0.8, 0.8, 1.0]
  shape: box
  yaw: 0.0
  color: [0.7, 0.55, 0.35]
- center: [-2.0, 2.5]
  size: [1.2, 0.5, 0.9]
  shape: box
  yaw: 0.5
  color: [0.55, 0.38, 0.22]
- center: [1.0, -2.8]
  size: [0.6, 1.4, 1.1]
  shape: box
  yaw: -0.3
  color: [0.5, 0.5, 0.52]
- center: [-2.5, -1.5]
  radius: 0.35
  height: 1.2
  shape: cylinder
  color: [0.25, 0.35, 0.6]
- center: [3.2, -2.2]
  radius: 0.25
  height: 1.0
  shape: cylinder
  color: [0.4, 0.5, 0.6]
- center: [-3.4, 0.2]
  size: [0.5, 0.5, 0.7]
  shape: box
  yaw: 0.8
  color: [0.7, 0.55, 0.35]
persons: []
robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
generator: ''
seed: null
