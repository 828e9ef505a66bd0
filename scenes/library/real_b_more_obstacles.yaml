name: real_b_more_obstacles
schema: tracktwin/scene@1
description: 'Real scenario (b): more obstacles, unseen layout'
floor:
  size: [6.4, 6.4]
  color: [0.55, 0.55, 0.55]
walls:
- start: [-3.075, -3.075]
  end: [3.075, -3.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [3.075, -3.075]
  end: [3.075, 3.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [3.075, 3.075]
  end: [-3.075, 3.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [-3.075, 3.075]
  end: [-3.075, -3.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
obstacles:
- center: [-1.2, 1.4]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 0.2
  color: [0.7, 0.55, 0.35]
- center: [0.0, -0.6]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 0.6
  color: [0.7, 0.55, 0.35]
- center: [1.4, 0.9]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 1.1
  color: [0.7, 0.55, 0.35]
- center: [1.8, -1.7]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 0.0
  color: [0.7, 0.55, 0.35]
- center: [-0.3, 2.3]
  size: [0.5, 0.4, 0.45]
  shape: box
  yaw: 0.4
  color: [0.7, 0.55, 0.35]
- center: [-1.6, -1.5]
  radius: 0.2
  height: 0.9
  shape: cylinder
  color: [0.4, 0.5, 0.6]
- center: [0.8, 2.0]
  radius: 0.15
  height: 1.1
  shape: cylinder
  color: [0.4, 0.5, 0.6]
persons: []
robot_start: {x: -2.4, y: 0.0, yaw: 0.0}
generator: ''
seed: null
