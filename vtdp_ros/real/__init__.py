"""The real cell's ROS-free cores: GelSight Mini reconstruction, the digital twin of the UR5, calibrations and the
sim-to-real alignment used to deploy VT-DP (no rclpy imports here)."""
