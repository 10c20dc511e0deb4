"""Bringup of the RRR node graph as processes, trial runner and the simulated demo job."""
