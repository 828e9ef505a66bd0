name: env2_office
schema: tracktwin/scene@1
description: 'Paper env 2: office with a narrow corridor, doors, rooms and a large open area'
floor:
  size: [20.4, 14.4]
  color: [0.55, 0.55, 0.55]
walls:
- start: [-10.075, -7.075]
  end: [10.075, -7.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [10.075, -7.075]
  end: [10.075, 7.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [10.075, 7.075]
  end: [-10.075, 7.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [-10.075, 7.075]
  end: [-10.075, -7.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [-10.0, 3.4]
  end: [-7.65, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [-6.75, 3.4]
  end: [-6.0, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [-6.0, 3.4]
  end: [-5.25, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [-4.35, 3.4]
  end: [-2.0, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [-6.0, 3.4]
  end: [-6.0, 7.0]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [-2.0, 3.4]
  end: [0.35, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [1.25, 3.4]
  end: [2.0, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [-2.0, 3.4]
  end: [-2.0, 7.0]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [2.0, 3.4]
  end: [2.75, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [3.65, 3.4]
  end: [6.0, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [2.0, 3.4]
  end: [2.0, 7.0]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [6.0, 3.4]
  end: [8.35, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [9.25, 3.4]
  end: [10.0, 3.4]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [6.0, 3.4]
  end: [6.0, 7.0]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [-10.0, 2.0]
  end: [-6.0, 2.0]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [-4.0, 2.0]
  end: [3.0, 2.0]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
- start: [5.0, 2.0]
  end: [10.0, 2.0]
  thickness: 0.12
  height: 1.0
  color: [0.8, 0.8, 0.78]
obstacles:
- center: [-6.0, -2.0]
  size: [1.6, 0.8, 0.75]
  shape: box
  yaw: 0.0
  color: [0.55, 0.38, 0.22]
- center: [-6.0, -4.5]
  size: [1.6, 0.8, 0.75]
  shape: box
  yaw: 0.0
  color: [0.55, 0.38, 0.22]
- center: [-1.5, -3.0]
  size: [0.8, 3.0, 0.75]
  shape: box
  yaw: 0.0
  color: [0.55, 0.38, 0.22]
- center: [2.5, -1.0]
  radius: 0.3
  height: 2.5
  shape: cylinder
  color: [0.5, 0.5, 0.52]
- center: [6.5, -4.0]
  radius: 0.3
  height: 2.5
  shape: cylinder
  color: [0.5, 0.5, 0.52]
- center: [7.0, -0.5]
  size: [2.0, 0.6, 1.8]
  shape: box
  yaw: 0.0
  color: [0.5, 0.5, 0.52]
- center: [-8.5, 5.5]
  size: [1.2, 0.7, 0.75]
  shape: box
  yaw: 0.0
  color: [0.55, 0.38, 0.22]
- center: [-4.0, 6.0]
  size: [1.2, 0.7, 0.75]
  shape: box
  yaw: 1.5707963267948966
  color: [0.55, 0.38, 0.22]
- center: [0.5, 5.0]
  size: [0.5, 0.5, 1.2]
  shape: box
  yaw: 0.0
  color: [0.7, 0.55, 0.35]
- center: [4.0, 6.2]
  size: [1.6, 0.6, 0.75]
  shape: box
  yaw: 0.0
  color: [0.55, 0.38, 0.22]
- center: [8.5, 4.8]
  size: [0.5, 1.6, 1.8]
  shape: box
  yaw: 0.0
  color: [0.5, 0.5, 0.52]
persons: []
robot_start: {x: -8.5, y: 2.7, yaw: 0.0}
generator: ''
seed: null
