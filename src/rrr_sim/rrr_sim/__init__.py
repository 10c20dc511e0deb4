"""Simulated RRR robot plant: rigid-body dynamics, friction, base flexibility, delay, encoders, homing sensors."""
