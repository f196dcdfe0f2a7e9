"""Shared fixtures: small problems built on the public GridProblem interface."""

from __future__ import annotations

import atexit
import gc
import os
import shutil
import tempfile

import mgap_jax

mgap_jax.configure()  # before any JAX computation, as the command does: the small-loop kernels

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mgap_jax import config as config_module  # noqa: E402
from mgap_jax import float64  # noqa: E402
from mgap_jax.core.problem import Goal, GridProblem  # noqa: E402

# The command's persistent compilation cache stays off in tests (cli.main runs in-process here
# and would otherwise write to the user's cache); test_cli checks it separately.
os.environ.setdefault("MGAP_CACHE_DIR", "")

# The suite's own persistent compilation cache, in a temporary directory removed at the end: the
# same program (a wing mesh's solver, a learning block) is compiled by several test modules, and
# their compiled programs are released after each module (below), so a later module reads the
# executable back instead of compiling it again.
_XLA_CACHE = tempfile.mkdtemp(prefix="mgap-tests-xla-")
atexit.register(shutil.rmtree, _XLA_CACHE, ignore_errors=True)
jax.config.update("jax_compilation_cache_dir", _XLA_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Each test module's compiled programs are released after it: the whole suite in one
    process would otherwise keep thousands of XLA executables, each holding its own memory
    mappings, until the process reaches the kernel's map limit (``vm.max_map_count``, 65,530)
    and XLA's next compilation crashes (seen in ``test_wing`` after about 560 tests)."""
    yield
    jax.clear_caches()
    gc.collect()


class BowlProblem(GridProblem):
    """A 2-D test problem: the metric is a paraboloid with its peak at ``centre``."""

    name = "bowl"
    reward = "gradient"

    def __init__(self, centre=(3.0, 2.0), spacing=(1.0, 1.0), goal_range=1.0):
        self.state_names = ("a", "b")
        self.state_units = ("-", "-")
        self.lower = (0.0, 0.0)
        self.upper = (8.0, 6.0)
        self.spacing = tuple(spacing)
        self.centre = np.asarray(centre)
        self.goal = Goal(value=0.0, range=goal_range)
        self.goal_factor = None

    def features(self, points):
        offset = np.asarray(points) - self.centre
        return {"metric": -np.sum(offset**2, axis=-1), "sink": np.zeros(len(points), bool)}


@pytest.fixture
def bowl():
    return BowlProblem()


@pytest.fixture
def x64():
    """64-bit JAX for one test, restored afterwards."""
    with float64():
        yield


def bowl_config(**sections):
    """A small configuration for the bowl problem (2 levels, gf 0.5, PC every 100 episodes);
    ``sections`` update its sections' keys."""
    base = {
        "problem": {"name": "bowl"},
        "learning": {"epsilon_start": 1.0, "epsilon_end": 0.2, "epsilon_episodes": 300},
        "aag": {"levels": 2, "gf": 0.5},
        "pc": {"every": 100, "rollouts": 200},
        "budget": {"episodes": 600},
    }
    for key, values in sections.items():
        base.setdefault(key, {}).update(values)
    return config_module.from_dict(base)
