# Leader arm hardware: a second ARX5, back-drivable; follower efforts fed back (bilateral).
type: tamma_arx5_leader
backend: real
model: X5
interface: can1
bilateral: ${lerobot_default:teleop,tamma_arx5_leader,bilateral}
