"""Training of the SmartBSP actors with PPO (needs torch: the `train` extra)."""
