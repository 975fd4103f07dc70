# --env.type=tamma_arx5_desk: the simulated ARX5 desk (tasks: bowl, drawer, lemon_bowl, lemon_drawer).
# n_points and the crop box must match the training clouds (tamma-add-pointclouds' defaults do).
type: tamma_arx5_desk
task: drawer
n_points: ${lerobot_default:env,tamma_arx5_desk,n_points}
episode_length: ${lerobot_default:env,tamma_arx5_desk,episode_length}  # null: the task's own length
noise: false                  # true: D435-like depth noise
