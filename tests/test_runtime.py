"""mgap_jax.runtime: nothing global changes on import; configure() sets XLA's small-loop option
only when asked, and says once when it comes too late. Each case runs in a fresh interpreter,
since the option is read once when JAX's backend starts."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


def _python(code: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-W", "always", "-c", code], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_the_package_and_its_modules_changes_no_xla_flags():
    got = _python(
        "import json, os, mgap_jax.cli, mgap_jax.runs.driver, mgap_jax.envs\n"
        "import mgap_jax.reproduction.reproduce\n"
        "from jax._src import xla_bridge\n"
        "print(json.dumps({'flags': os.environ.get('XLA_FLAGS'),"
        " 'started': xla_bridge.backends_are_initialized()}))")
    assert got == {"flags": None, "started": False}


@pytest.mark.slow  # about 2 s here (2 cores)
def test_configure_before_the_backend_starts_sets_the_option():
    got = _python(
        "import json, os, warnings, mgap_jax, jax.numpy as jnp\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    first = mgap_jax.configure(); jnp.zeros(2).block_until_ready()\n"
        "    again = mgap_jax.configure()\n"
        "print(json.dumps({'first': first, 'again': again, 'flags': os.environ['XLA_FLAGS'],"
        " 'warnings': len(w)}))")
    assert got["first"] is True and got["again"] is True and got["warnings"] == 0
    assert got["flags"] == mgap_jax_small_loops()


@pytest.mark.slow  # about 4 s here (2 cores)
def test_configure_after_the_backend_started_warns_once_and_says_so():
    got = _python(
        "import json, os, warnings, mgap_jax, jax.numpy as jnp\n"
        "jnp.zeros(2).block_until_ready()\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    results = [mgap_jax.configure(), mgap_jax.configure()]\n"
        "print(json.dumps({'results': results, 'flags': os.environ.get('XLA_FLAGS'),"
        " 'messages': [str(x.message) for x in w],"
        " 'kinds': [x.category.__name__ for x in w]}))")
    assert got["results"] == [False, False]
    assert got["flags"] is None  # nothing set that could not take effect
    assert got["kinds"] == ["LateConfigurationWarning"]
    assert "before the first JAX computation" in got["messages"][0]


@pytest.mark.slow  # about 2 s here (2 cores)
def test_flags_the_user_chose_are_left_alone(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=foo=1")
    code = "import os, mgap_jax; print(mgap_jax.configure(), os.environ['XLA_FLAGS'])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=dict(os.environ))
    assert out.stdout.split() == ["True", "--xla_backend_extra_options=foo=1"]


def mgap_jax_small_loops() -> str:
    return "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=100000"
