"""The teleoperation (haptic) path of the node, ROS-free: the FE on its own thread, a local
model of the wrench at the blade, and the guard on the output."""
