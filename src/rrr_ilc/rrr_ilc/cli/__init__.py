"""The commands of rrr_ilc (ROS plumbing over the ROS-free cores of the package):
rrr-identify, rrr-frf, rrr-ilc-design, rrr-learn and the main job rrr-main."""
