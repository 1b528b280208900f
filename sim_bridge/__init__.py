"""PyBullet cell: UR5 + tactile gripper + D415, tasks, skill envs. Imports no rclpy."""
