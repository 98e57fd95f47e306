"""regrind-train: residual PPO (brax) in the MJX tracking env; writes the policy bundle."""
