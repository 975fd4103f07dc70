"""Motion planning: pinocchio inverse kinematics (``ik``), base navigation on an occupancy grid
(``navigation``), collision-free Panda arm planning (``arm``) and grasp/place primitives per object
category (``grasps``)."""
