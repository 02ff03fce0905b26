"""Simulation: the demo site, the synthetic world and renderer, the simulated MAVLink vehicle,
and replay of recorded logs."""
