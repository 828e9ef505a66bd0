"""Domain randomisation and sensor models, pure numpy/OpenCV (no SAPIEN, no torch).

Ranges by tier (startup / reset / interval) and what the twin randomises (params, domain), the depth
noise models (depth_models: clean, realsense, kinect), stereo matching for the active-stereo sensor, and
calibrated sensor profiles.
"""
