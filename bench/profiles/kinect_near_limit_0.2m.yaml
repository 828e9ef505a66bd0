schema: tracktwin/sensor-profile@1
model: kinect
source: "probe: the Kinect v1 model with its nearest reading at 0.2 m instead of 0.5 m"
params:
  min_depth: 0.2
