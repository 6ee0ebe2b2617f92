"""Pick policies (scripted and, next, stable-baselines3) for the tabletop environments."""
