"""ROS 2 side and validation: message codecs, bag / DDS / rclpy transports, discovery and the doctor,
sim-robot, record / replay, twin-follows-real and its live comparison, the policy node, depth-gap metrics
and reports, calibration, scan to twin, and `twin demo` (the top package: it may import every other).
"""
