# Subscene scanner for the mobile Panda: base stations around each table, wrist views aimed at it.
# null targets: the base's points of interest (in sim, rough table positions).
type: tamma_scanner
targets: null
views_per_target: ${lerobot_default:teleop,tamma_scanner,views_per_target}
