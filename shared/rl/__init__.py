"""Layer 3b, learning: the networks (section V), PPO (eqs. 2-4) and the SMDP agent (eqs. 5-6).
Never imports cvxpy."""
