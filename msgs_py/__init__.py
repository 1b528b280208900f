"""msgs_py: the topic contract (topics.py) and fast numpy <-> ROS message conversions. No logic."""
