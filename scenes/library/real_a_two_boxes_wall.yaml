name: real_a_two_boxes_wall
schema: tracktwin/scene@1
description: 'Real scenario (a): two boxes to avoid, then a wall'
floor:
  size: [7.4, 4.4]
  color: [0.55, 0.55, 0.55]
walls:
- start: [-3.575, -2.075]
  end: [3.575, -2.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [3.575, -2.075]
  end: [3.575, 2.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [3.575, 2.075]
  end: [-3.575, 2.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [-3.575, 2.075]
  end: [-3.575, -2.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
obstacles:
- center: [-1.4, 0.35]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 0.0
  color: [0.7, 0.55, 0.35]
- center: [0.2, -0.45]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 0.0
  color: [0.7, 0.55, 0.35]
persons: []
robot_start: {x: -3.0, y: 0.0, yaw: 0.0}
generator: ''
seed: null
