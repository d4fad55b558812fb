"""ELVIS on JAX + MuJoCo MJX: world model, GMM-MPPI planner, UCB-gated lambda returns, training loop."""
