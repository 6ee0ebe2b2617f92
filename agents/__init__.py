"""Pick policies (scripted and stable-baselines3) that act on estimated object poses.

Empty until the environment and estimator issues land.
"""
