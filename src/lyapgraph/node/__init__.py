"""One node (Algorithm 1): envs, nets, PPO, the Lyapunov fit, the node cache."""
