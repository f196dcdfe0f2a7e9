"""The JAX runtime settings mgap-jax asks for, set only when a caller asks: nothing here runs on
import.

* :func:`configure` asks XLA's CPU backend to compile small while loops as one kernel even when
  their body is a little larger than XLA's default estimate allows (1 kB of memory traffic). The
  learning block is such a loop, and past the default (an exploration schedule is enough) every
  step becomes a chain of separate kernels, 2.5-4 times slower. The option is an ``XLA_FLAGS``
  entry, read once when JAX's CPU backend starts: call :func:`configure` before the first JAX
  computation (the ``mgap`` command does). Called later, it warns once that it comes too late.
  ``XLA_FLAGS`` that already pass ``--xla_backend_extra_options`` are left alone.
* :func:`enable_compilation_cache` keeps compiled programs between processes (JAX's persistent
  compilation cache), in ``$MGAP_CACHE_DIR`` or ``~/.cache/mgap-jax/xla``.
* :func:`float64` runs a block with 64-bit JAX.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from pathlib import Path

import jax
from jax._src import xla_bridge  # backends_are_initialized: JAX has no public way to ask

SMALL_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=100000"

_warned_late = False


class LateConfigurationWarning(UserWarning):
    """:func:`configure` was called after JAX's backend had started, so it had no effect."""


def _backend_started() -> bool:
    started = getattr(xla_bridge, "backends_are_initialized", None)  # absent: assume started
    return True if started is None else bool(started())


def small_loops_requested() -> bool:
    """Whether ``XLA_FLAGS`` passes the small-loop option (or other backend options the user
    chose, which are left alone)."""
    return "xla_backend_extra_options" in os.environ.get("XLA_FLAGS", "")


def configure() -> bool:
    """Ask for the small-loop kernels (see the module docstring) in ``XLA_FLAGS``.

    Returns whether the option is in effect for this process: True when it was set (or already
    present) before JAX's backend started. When the backend has already started without it, the
    flag cannot take effect any more: the function warns once (a
    :class:`LateConfigurationWarning`) and returns False; learning still gives the same numbers,
    only slower.
    """
    global _warned_late
    if small_loops_requested():
        return True
    if _backend_started():
        if not _warned_late:
            _warned_late = True
            warnings.warn(
                "mgap_jax.configure() came after JAX's backend had started, so XLA's small-loop "
                "option cannot take effect and the learning block runs 2.5-4x slower; call it "
                "before the first JAX computation, or set XLA_FLAGS="
                f"{SMALL_LOOPS} before starting Python", LateConfigurationWarning, stacklevel=2)
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    os.environ["XLA_FLAGS"] = f"{flags} {SMALL_LOOPS}".strip()
    return True


def enable_compilation_cache() -> None:
    """Keep compiled programs between runs (JAX's persistent compilation cache) in
    ``$MGAP_CACHE_DIR``, by default ``$XDG_CACHE_HOME/mgap-jax/xla`` or
    ``~/.cache/mgap-jax/xla``; an empty ``MGAP_CACHE_DIR`` turns it off, and a cache directory the
    user configured for JAX is left as it is."""
    directory = os.environ.get("MGAP_CACHE_DIR")
    if directory == "":
        return
    if directory is None:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        directory = str(base / "mgap-jax" / "xla")
    if jax.config.jax_compilation_cache_dir:
        return
    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


@contextlib.contextmanager
def float64():
    """64-bit JAX inside the ``with`` block (``jax_enable_x64``), the previous setting restored
    after it."""
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", previous)
