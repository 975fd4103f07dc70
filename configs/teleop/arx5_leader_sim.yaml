# Scripted sim leader: the desk task's expert drives the follower (unattended demos).
type: tamma_arx5_leader
backend: sim
