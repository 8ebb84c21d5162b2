"""Pure-JAX DDPG (Lillicrap et al. 2016) as in Sect. 2.2 and 3 of the paper: networks, Adam,
replay, Ornstein-Uhlenbeck exploration and losses. No optax in library code."""
