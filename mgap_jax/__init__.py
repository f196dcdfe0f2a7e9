"""mgap-jax: MGAP (Q-learning + AAG + GA + PC) in JAX.

On import, the package asks XLA's CPU backend to compile small while loops as one kernel even
when their body is a little larger than XLA's default estimate allows (1 kB of memory traffic):
the learning block is such a loop, and past the default (an exploration schedule is enough) every
step becomes a chain of separate kernels, about 20 times slower. The option only takes effect if
JAX's CPU backend has not started yet, and it is left alone if ``XLA_FLAGS`` already passes
``--xla_backend_extra_options`` or if ``MGAP_KEEP_XLA_FLAGS=1`` is set.
"""

import contextlib
import os

__version__ = "0.1.0"

_SMALL_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=100000"


def _prefer_small_loop_kernels() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if os.environ.get("MGAP_KEEP_XLA_FLAGS") == "1" or "xla_backend_extra_options" in flags:
        return
    os.environ["XLA_FLAGS"] = f"{flags} {_SMALL_LOOPS}".strip()


_prefer_small_loop_kernels()


@contextlib.contextmanager
def float64():
    """64-bit JAX inside the ``with`` block (``jax_enable_x64``), the previous setting restored
    after it. JAX is imported here, not at the package's import (see the module docstring)."""
    import jax

    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", previous)
