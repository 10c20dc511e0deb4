"""Shared ROS 2 plumbing of the RRR stack: topic names, QoS, message packing, parameter validation."""
