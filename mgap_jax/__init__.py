"""mgap-jax: MGAP (Q-learning + AAG + GA + PC) in JAX."""

__version__ = "0.1.0"
