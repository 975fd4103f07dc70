"""Motion planning pieces: pinocchio inverse kinematics (``ik``)."""
