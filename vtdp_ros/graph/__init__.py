"""ROS-free cores of the node graph: safety, watchdogs, cropping/sampling, bag writing, rates."""
