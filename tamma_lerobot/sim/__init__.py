"""Simulators of our real-robot setups (MuJoCo), e.g. :mod:`tamma_lerobot.sim.arx5_desk`."""
