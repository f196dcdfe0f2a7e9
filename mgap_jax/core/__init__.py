"""Core learning: grids, tabular Q-learning, policy comparison, regions of interest, the basis
families, the GA and the approximations."""
