"""Domain randomisation and sensor models, pure numpy/OpenCV (no SAPIEN, no torch).

Filled by the domain-randomisation issue: samplers by tier (startup / reset / interval) and depth
noise models. Nothing here yet.
"""
