# ARX5 follower on the simulated desk (MuJoCo; its D435 is simulated too). Keys: TammaArx5FollowerConfig.
type: tamma_arx5_follower
backend: sim
task: drawer                  # bowl | drawer | lemon_bowl | lemon_drawer
max_relative_target: ${lerobot_default:robot,tamma_arx5_follower,max_relative_target}  # rad per action
