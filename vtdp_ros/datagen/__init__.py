"""VASK demonstration generation: record executed plans as rosbag2 (MCAP), filter by success and force."""
