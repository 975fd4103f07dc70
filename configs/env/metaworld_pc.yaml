# --env.type=metaworld_pc: a MetaWorld v3 task with DP3 point clouds (tamma_lerobot/envs/metaworld_pc.py).
# n_points must match the training clouds (record-metaworld n_points).
type: metaworld_pc
task: door-open-v3
n_points: ${lerobot_default:env,metaworld_pc,n_points}
episode_length: ${lerobot_default:env,metaworld_pc,episode_length}
