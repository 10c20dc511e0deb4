"""Test helpers that are real ROS nodes (used by tests/integration and bench/)."""
