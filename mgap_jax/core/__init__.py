"""Core learning: grids, tabular Q-learning, policy comparison, regions of interest, the basis
families, the GA and the approximations. Imports only :mod:`mgap_jax.config` and
:mod:`mgap_jax.runtime` from outside ``core``."""
