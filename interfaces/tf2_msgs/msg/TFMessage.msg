# tf2_msgs/TFMessage, as the vendors' drivers publish it on /tf and /tf_static (the same fields, so the same
# DDS type and type hash). Only this message: the wheels' rclpy needs nothing else of tf2_msgs.
geometry_msgs/TransformStamped[] transforms
