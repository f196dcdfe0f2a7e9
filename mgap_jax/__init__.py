"""mgap-jax: MGAP (Q-learning + AAG + GA + PC) in JAX.

Importing the package changes no global state. Call :func:`configure` before the first JAX
computation to get XLA's small-loop kernels, which make the learning block 2.5-4 times faster on a
CPU (the ``mgap`` command does; see :mod:`mgap_jax.runtime`). The entry points
(:mod:`mgap_jax.api`): :func:`run` any configuration, :func:`save` and :func:`load` its run
directory, :func:`sweep` over configuration values, :func:`preset` by name.
"""

from .runtime import configure, enable_compilation_cache, float64  # noqa: I001 (first: no JAX state)
from .api import build_problem, load, preset, run, save, sweep

__version__ = "0.1.0"

__all__ = ["build_problem", "configure", "enable_compilation_cache", "float64", "load", "preset",
           "run", "save", "sweep", "__version__"]
