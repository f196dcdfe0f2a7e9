"""One XLA CPU device per core for a benchmark, set in ``XLA_FLAGS`` before JAX starts.

``--devices N`` on the benchmark's command line sets the count (default: the core count); a
count already in ``XLA_FLAGS`` is left alone. Import and call :func:`force_cpu_devices` before
anything imports JAX.
"""

from __future__ import annotations

import os
import platform
import sys

import mgap_jax


def devices_from_argv() -> int:
    for i, arg in enumerate(sys.argv):
        if arg == "--devices" and i + 1 < len(sys.argv):
            return int(sys.argv[i + 1])
        if arg.startswith("--devices="):
            return int(arg.split("=", 1)[1])
    return os.cpu_count() or 1


def force_cpu_devices() -> None:
    """One CPU device per core (see the module docstring), and XLA's small-loop kernels as the
    ``mgap`` command asks for them (:func:`mgap_jax.configure`), both before JAX starts."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = (
            f"{flags} --xla_force_host_platform_device_count={devices_from_argv()}".strip())
    mgap_jax.configure()


def machine() -> dict:
    """The machine a benchmark ran on, for its JSON: processor, CPU model and count, platform."""
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f
                          if line.startswith("model name")), "")
    except OSError:
        pass
    return dict(processor=platform.processor(), cpu_model=model, cpu_count=os.cpu_count(),
                machine=platform.machine(), platform=platform.platform(),
                python=platform.python_version())
