name: env3_cafe
schema: tracktwin/scene@1
description: 'Paper env 3: a cafe with tables, chairs, a counter and walking persons'
floor:
  size: [12.4, 10.4]
  color: [0.55, 0.55, 0.55]
walls:
- start: [-6.075, -5.075]
  end: [6.075, -5.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [6.075, -5.075]
  end: [6.075, 5.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [6.075, 5.075]
  end: [-6.075, 5.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
- start: [-6.075, 5.075]
  end: [-6.075, -5.075]
  thickness: 0.15
  height: 1.2
  color: [0.8, 0.8, 0.78]
obstacles:
- center: [0.0, 4.2]
  size: [5.0, 0.7, 1.1]
  shape: box
  yaw: 0.0
  color: [0.55, 0.38, 0.22]
- center: [-4.0, 1.5]
  size: [0.8, 0.8, 0.75]
  shape: table
  yaw: 0.0
  top_thickness: 0.04
  leg_radius: 0.025
  color: [0.55, 0.38, 0.22]
- center: [-3.3092042544978364, 1.7920637567314879]
  shape: chair
  yaw: 3.541592653589793
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-4.598332505605269, 1.95221478606534]
  shape: chair
  yaw: 5.635987755982988
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-4.092463239896895, 0.7557214572031724]
  shape: chair
  yaw: 7.730382858376184
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-1.0, 1.0]
  size: [0.8, 0.8, 0.75]
  shape: table
  yaw: 0.0
  top_thickness: 0.04
  leg_radius: 0.025
  color: [0.55, 0.38, 0.22]
- center: [-0.3092042544978362, 1.2920637567314879]
  shape: chair
  yaw: 3.541592653589793
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-1.5983325056052686, 1.45221478606534]
  shape: chair
  yaw: 5.635987755982988
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-1.0924632398968952, 0.2557214572031724]
  shape: chair
  yaw: 7.730382858376184
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [2.5, 1.5]
  size: [0.8, 0.8, 0.75]
  shape: table
  yaw: 0.0
  top_thickness: 0.04
  leg_radius: 0.025
  color: [0.55, 0.38, 0.22]
- center: [3.1907957455021636, 1.7920637567314879]
  shape: chair
  yaw: 3.541592653589793
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [1.9016674943947314, 1.95221478606534]
  shape: chair
  yaw: 5.635987755982988
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [2.407536760103105, 0.7557214572031724]
  shape: chair
  yaw: 7.730382858376184
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-3.5, -2.0]
  size: [0.8, 0.8, 0.75]
  shape: table
  yaw: 0.0
  top_thickness: 0.04
  leg_radius: 0.025
  color: [0.55, 0.38, 0.22]
- center: [-2.8092042544978364, -1.7079362432685121]
  shape: chair
  yaw: 3.541592653589793
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-4.098332505605269, -1.54778521393466]
  shape: chair
  yaw: 5.635987755982988
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-3.592463239896895, -2.7442785427968275]
  shape: chair
  yaw: 7.730382858376184
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [0.5, -2.5]
  size: [0.8, 0.8, 0.75]
  shape: table
  yaw: 0.0
  top_thickness: 0.04
  leg_radius: 0.025
  color: [0.55, 0.38, 0.22]
- center: [1.1907957455021638, -2.207936243268512]
  shape: chair
  yaw: 3.541592653589793
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [-0.09833250560526863, -2.04778521393466]
  shape: chair
  yaw: 5.635987755982988
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [0.40753676010310486, -3.2442785427968275]
  shape: chair
  yaw: 7.730382858376184
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [4.0, -1.8]
  size: [0.8, 0.8, 0.75]
  shape: table
  yaw: 0.0
  top_thickness: 0.04
  leg_radius: 0.025
  color: [0.55, 0.38, 0.22]
- center: [4.690795745502164, -1.5079362432685122]
  shape: chair
  yaw: 3.541592653589793
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [3.401667494394731, -1.34778521393466]
  shape: chair
  yaw: 5.635987755982988
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
- center: [3.907536760103105, -2.5442785427968277]
  shape: chair
  yaw: 7.730382858376184
  seat: [0.42, 0.42]
  seat_height: 0.45
  back_height: 0.9
  leg_radius: 0.015
  color: [0.25, 0.35, 0.6]
persons:
- start: [-5.0, -0.4]
  motion: waypoints
  waypoints:
  - [5.0, -0.4]
  loop: true
  speed: 1.0
  height: 1.7
  color: [0.75, 0.55, 0.45]
  yields: false
- start: [5.3, -4.0]
  motion: waypoints
  waypoints:
  - [5.3, 3.0]
  loop: true
  speed: 0.8
  height: 1.7
  color: [0.3, 0.45, 0.35]
  yields: false
- start: [0.0, 3.2]
  motion: random_walk
  waypoints: []
  loop: true
  speed: 0.7
  height: 1.7
  color: [0.55, 0.3, 0.3]
  yields: false
robot_start: {x: -5.0, y: -4.0, yaw: 0.6}
generator: ''
seed: null
