# Franka Panda on a Hermes base in the simulated TaMMa room. Keys: the tamma_mobile_panda config.
type: tamma_mobile_panda
backend: sim
base_action: goal             # goal: base_goal_{x,y,yaw}.pos (the base navigates) | velocity
