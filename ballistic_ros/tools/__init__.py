"""Developer tools (synthetic demo bag, ...); ROS-free."""
