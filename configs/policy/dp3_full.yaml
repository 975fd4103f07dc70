# DP3 with the reference recipe (Ze et al. 2024; preset=full: 512/1024/2048 U-Net, 255 M parameters).
# Listed: the fields usually swept. ${lerobot_default:...} is DP3Config's own default, so these keys
# change nothing unless overridden; set any other DP3Config field with +policy.<field>=value
# (every field is documented in tamma_lerobot/policies/dp3/configuration_dp3.py).
type: dp3
preset: full
push_to_hub: false            # LeRobot's default is true, which then requires policy.repo_id
device: ${lerobot_default:policy,dp3,device}   # null: cuda when available, else cpu
n_obs_steps: ${lerobot_default:policy,dp3,n_obs_steps}
horizon: ${lerobot_default:policy,dp3,horizon}
n_action_steps: ${lerobot_default:policy,dp3,n_action_steps}
num_inference_steps: ${lerobot_default:policy,dp3,num_inference_steps}
use_pc_color: ${lerobot_default:policy,dp3,use_pc_color}
use_ema: ${lerobot_default:policy,dp3,use_ema}
optimizer_lr: ${lerobot_default:policy,dp3,optimizer_lr}
scheduler_warmup_steps: ${lerobot_default:policy,dp3,scheduler_warmup_steps}
scheduler_decay_steps: ${lerobot_default:policy,dp3,scheduler_decay_steps}   # null: decay over train.steps
inference_dtype: ${lerobot_default:policy,dp3,inference_dtype}
inference_backend: ${lerobot_default:policy,dp3,inference_backend}
