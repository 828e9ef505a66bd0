"""ROS 2 side: message codecs, bag / DDS / rclpy transports, twin-follows-real, depth-gap metrics.

Filled by the ROS 2 bridge and gap-report issues. Nothing here yet.
"""
