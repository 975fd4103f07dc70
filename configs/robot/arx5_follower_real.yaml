# ARX5 follower hardware (pip install -e ".[arx5,realsense]"). Check model before the first run:
# X5 and L5 differ in base motors and the wrong one is dangerous.
type: tamma_arx5_follower
backend: real
model: X5
interface: can0
max_relative_target: ${lerobot_default:robot,tamma_arx5_follower,max_relative_target}  # rad per action
cameras:
  d435:
    type: tamma_realsense
    serial_number_or_name: ???
    width: 640
    height: 480
    fps: 30
