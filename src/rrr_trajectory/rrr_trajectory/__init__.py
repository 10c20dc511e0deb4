"""Operational-space tip trajectories: start-up segment, circles, writing task, exciting trajectories."""
