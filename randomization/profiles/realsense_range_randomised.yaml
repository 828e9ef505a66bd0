# A sensor profile (randomization/sensor_profile.py) for `twin train --sensor-profile ... --randomize`.
schema: tracktwin/sensor-profile@1
model: realsense
source: 'hand-written: the D435 defaults with their documented ranges, plus randomised
  range limits (nearest 0.2-0.6 m, farthest 4-10 m), so that a policy meets sensors
  that read less far (Kinect v1: 0.5-4.5 m) or less near'
params: {}
ranges:
  disparity_sigma_px:
    low: 0.05
    high: 0.15
    tier: reset
  correlated_sigma_px:
    low: 0.0
    high: 0.06
    tier: reset
  hole_rate:
    low: 0.0
    high: 0.008
    tier: reset
  edge_hole_prob:
    low: 0.3
    high: 0.8
    tier: reset
  flying_pixel_prob:
    low: 0.1
    high: 0.5
    tier: reset
  projector_shadow_dropout:
    low: 0.3
    high: 0.9
    tier: reset
  dark_reflectivity:
    low: 0.08
    high: 0.25
    tier: reset
  grazing_angle_deg:
    low: 75.0
    high: 85.0
    tier: reset
  grazing_dropout:
    low: 0.1
    high: 0.6
    tier: reset
  min_depth:
    low: 0.2
    high: 0.6
    tier: reset
  max_depth:
    low: 4.0
    high: 10.0
    tier: reset
