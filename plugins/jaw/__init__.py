"""Parallel-jaw gripper: antipodal grasps per pixel and yaw, in the GG-CNN / GR-ConvNet map representation."""
