"""mgap-jax: MGAP (Q-learning + AAG + GA + PC) in JAX.

Importing the package changes no global state. Call :func:`configure` before the first JAX
computation to get XLA's small-loop kernels, which make the learning block 2.5-4 times faster on a
CPU (the ``mgap`` command does; see :mod:`mgap_jax.runtime`).
"""

from .runtime import configure, enable_compilation_cache, float64

__version__ = "0.1.0"

__all__ = ["configure", "enable_compilation_cache", "float64", "__version__"]
