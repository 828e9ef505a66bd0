schema: tracktwin/sensor-profile@1
model: kinect
source: "probe: the Kinect v1 model with its farthest reading at 10 m instead of 4.5 m"
params:
  max_depth: 10.0
