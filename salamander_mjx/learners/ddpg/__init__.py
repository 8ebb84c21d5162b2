"""Pure-JAX DDPG (Lillicrap et al. 2016) as in Sect. 2.2 and 3 of the paper: networks, replay,
Ornstein-Uhlenbeck exploration, losses, the update (`learner`), the jitted training chunks
(`train`) and the `Learner` entry (`agent`). Adam is the shared `salamander_mjx.optim`, the MLP
the shared `salamander_mjx.mlp`. No optax in library code."""
