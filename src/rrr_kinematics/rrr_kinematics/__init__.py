"""Robot description (DH table, URDF, inertials), closed-form kinematics and pinocchio dynamics of the RRR arm."""
