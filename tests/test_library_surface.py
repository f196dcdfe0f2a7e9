"""The library's surface (issue 21): ``mgap_jax.run`` and ``mgap_jax.sweep`` with a problem of
one's own, the README's short grid keys, the checks of a ``GridProblem``'s attributes, the public
builders of the compiled learning block's inputs, donation on the CPU and the backend's choice of
``items_in_parallel``."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mgap_jax
from mgap_jax import config as config_module
from mgap_jax.config import ConfigError
from mgap_jax.core import learning, policy
from mgap_jax.core import qlearning as ql
from mgap_jax.core.grids import Grid
from mgap_jax.core.problem import Goal, GridProblem
from mgap_jax.runs import driver
from mgap_jax.runs import sweep as sweep_module


class Peak(GridProblem):
    """A tiny problem of one's own (not in ``mgap_jax.envs.PROBLEMS``): 5 x 5 vertices, the
    metric peaking at (2, 2)."""

    name = "peak"
    reward = "gradient"

    def __init__(self, goal_range=1.0):
        self.state_names = ("a", "b")
        self.state_units = ("-", "-")
        self.lower = (0.0, 0.0)
        self.upper = (4.0, 4.0)
        self.spacing = (1.0, 1.0)
        self.goal = Goal(value=0.0, range=goal_range)

    def features(self, points):
        offset = np.asarray(points, np.float64) - 2.0
        return {"metric": -np.sum(offset**2, axis=-1)}


def small_config(**sections):
    """A configuration with no ``[problem] name``: one level, one block of 50 episodes."""
    base = {
        "learning": {"epsilon_start": 1.0, "epsilon_end": 0.2, "epsilon_episodes": 30},
        "aag": {"enabled": False},
        "pc": {"every": 50, "rollouts": 20},
        "budget": {"episodes": 50},
        "run": {"seeds": 2, "final_rollouts": 50},
    }
    for key, values in sections.items():
        base.setdefault(key, {}).update(values)
    return config_module.from_dict(base)


@pytest.fixture(scope="module")
def run_result():
    return mgap_jax.run(small_config(), problem=Peak())


def test_run_with_a_problem_of_ones_own_needs_no_problem_name(run_result):
    assert run_result.config.problem == {"name": "peak"}
    assert run_result.problem["name"] == "peak"
    assert run_result.final_success.shape == (2,)
    assert run_result.levels[0].regions[0].episodes.tolist() == [50, 50]


def test_a_config_without_problem_name_or_problem_is_refused_in_one_line():
    with pytest.raises(ConfigError, match=r"^problem.name: missing") as error:
        mgap_jax.run(small_config())
    assert "\n" not in str(error.value)


def test_sweep_takes_the_readmes_short_keys_and_a_problem(run_result):
    # two points of one seed: a batch of two runs, as the run's (one compilation)
    result = mgap_jax.sweep(small_config(), {"alpha": [0.01, 0.05]}, 1, problem=Peak())
    assert result.grid == {"learning.alpha": [0.01, 0.05]}
    assert result.groups == 1 and len(result.rows) == 2
    # the point with the config's alpha is the single run of its seed
    assert result.rows[0]["final_success"] == run_result.final_success[0]


def test_short_keys_are_one_function_for_the_command_and_the_library():
    assert sweep_module.expand_key("alpha") == "learning.alpha"
    assert sweep_module.expand_key("gf") == "aag.gf"
    assert sweep_module.expand_key("episodes") == "budget.episodes"
    assert sweep_module.parse_grid(["alpha=0.1", "gf=0.5"]) == {"learning.alpha": [0.1],
                                                                "aag.gf": [0.5]}
    with pytest.raises(ConfigError, match="unknown key"):
        sweep_module.expand_key("alpah")
    with pytest.raises(ConfigError, match="given twice"):
        sweep_module.expand_grid({"alpha": [0.1], "learning.alpha": [0.2]})
    with pytest.raises(ConfigError, match="cannot be a grid key"):
        mgap_jax.sweep(small_config(), {"seed": [1, 2]}, 1, problem=Peak())
    with pytest.raises(ConfigError, match=r"problem.spacing: the problem was given"):
        mgap_jax.sweep(small_config(), {"problem.spacing": [[1.0, 1.0]]}, 1, problem=Peak())


# ------------------------------------------------------------------- a GridProblem's attributes


def _broken(**attributes):
    """A Peak subclass whose ``__init__`` does not call the base's and sets ``attributes``
    after Peak's."""

    class Broken(Peak):
        def __init__(self):
            Peak.__init__(self)
            for key, value in attributes.items():
                setattr(self, key, value)

    return Broken


@pytest.mark.parametrize(
    ("attributes", "error", "expected"),
    [
        ({"name": None}, TypeError, "Broken.name: expected a non-empty string, got None"),
        ({"name": ""}, TypeError, "Broken.name: expected a non-empty string"),
        ({"reward": "smooth"}, ValueError, "Broken.reward: expected one of"),
        ({"goal": 0.5}, TypeError, "Broken.goal: expected a mgap_jax.core.problem.Goal"),
        ({"goal": None}, TypeError, "Broken.goal: missing"),
        ({"spacing": (1.0, -1.0)}, ValueError, "Broken.spacing: expected a list of positive"),
        ({"upper": (4.0,)}, ValueError, "Broken.upper: expected 2 values"),
        ({"upper": (0.0, 4.0)}, ValueError, "Broken.upper: expected upper > lower"),
        ({"lower": "ab"}, ValueError, "Broken.lower: expected a list of finite numbers"),
        ({"state_names": ("a",)}, ValueError, "Broken.state_names: expected 2 entries"),
        ({"goal_factor": 2.0}, ValueError, "Broken.goal_factor: expected None or a number"),
    ],
)
def test_a_problems_attributes_are_checked_when_it_is_built(attributes, error, expected):
    with pytest.raises(error) as raised:
        _broken(**attributes)()
    assert str(raised.value).startswith(expected) and "\n" not in str(raised.value)


def test_a_problem_without_name_and_one_broken_after_it_was_built():
    class Nameless(GridProblem):  # no name, and an __init__ that calls no base __init__
        reward = "gradient"

        def __init__(self):
            self.state_names, self.state_units = ("a",), ("-",)
            self.lower, self.upper, self.spacing = (0.0,), (4.0,), (1.0,)
            self.goal = Goal(value=0.0, range=1.0)

        def features(self, points):
            return {"metric": np.asarray(points)[:, 0]}

    with pytest.raises(TypeError, match=r"^Nameless.name: expected a non-empty string"):
        Nameless()
    problem = Peak()
    problem.reward = "smooth"  # the driver checks again at its entry
    with pytest.raises(ValueError, match=r"^Peak.reward: expected one of"):
        mgap_jax.run(small_config(), problem=problem)


# ------------------------------------------------------------------------ the public builders


def test_learn_batch_from_the_public_builder_is_the_drivers_block(run_result):
    inputs = driver.learning_inputs(small_config(), Peak())
    state = ql.learn_batch(*inputs)
    region = run_result.levels[0].regions[0]
    size = region.grid.size
    np.testing.assert_array_equal(np.asarray(state.q)[:, 0, :size], region.q)
    np.testing.assert_array_equal(np.asarray(state.visits)[:, 0, :size], region.visits)
    # the pause's evaluation from the same inputs is the driver's success
    seeds = run_result.seeds
    evaluation = policy.evaluate_batch(
        inputs.tables, state.q, jnp.zeros(state.visits.shape, jnp.int32),
        inputs.params.max_steps, driver.item_keys(seeds, 1, 1, 0, 1), 20)
    np.testing.assert_array_equal(np.asarray(evaluation.success, np.float64)[:, 0],
                                  region.success)


def test_the_core_builders_without_the_driver():
    problem = Peak()
    grid = Grid.make(problem.lower, problem.upper, problem.spacing)
    metric = problem.features(grid.vertices())["metric"]
    goal = problem.goal.satisfied(metric, 1.0)
    tables = ql.region_tables([grid], [metric], [goal])
    region = driver.make_region(problem, grid, None, 1.0, np.zeros((2, grid.size, 4)))
    for mine, theirs in zip(tables, driver.region_tables([region]), strict=True):
        np.testing.assert_array_equal(np.asarray(mine), np.asarray(theirs))
    params = ql.grid_params((2, 1), goal_value=0.0, max_steps=40, alpha=[[0.1], [0.2]])
    assert params.hyper.alpha.shape == (2, 1) and params.max_steps.dtype == jnp.int32
    with pytest.raises(ValueError, match="expected a metric of shape"):
        ql.region_tables([grid], [metric[:-1]], [goal])


def test_no_donation_warning_on_cpu_and_a_state_can_be_used_again():
    assert learning.platform_of() == "cpu" and not learning.donates("cpu")
    inputs = driver.learning_inputs(small_config(), Peak())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "Some donated buffers were not usable" would raise
        first = ql.learn_batch(*inputs)
        again = ql.learn_batch(*inputs)  # the same state, used a second time
        learner = ql.GridLearner(inputs.spec, inputs.tables)
        third = learner.learn(inputs.params, inputs.state, inputs.keys, inputs.target_episodes)
    assert float(jnp.sum(inputs.state.q)) == 0.0  # still readable, unchanged
    np.testing.assert_array_equal(np.asarray(first.q), np.asarray(again.q))
    np.testing.assert_array_equal(np.asarray(first.q), np.asarray(third.q))


# --------------------------------------------------------------------------- items_in_parallel


def test_items_in_parallel_auto_is_sequential_on_cpu_and_parallel_elsewhere():
    assert config_module.from_dict({}).learning.items_in_parallel == "auto"
    spec = driver.learning_inputs(small_config(), Peak()).spec
    assert spec.items_in_parallel == "auto"
    assert spec.resolved(8, jax.default_backend()).items_in_parallel is False  # lax.map
    assert spec.resolved(8, "gpu").items_in_parallel == 8
    assert learning.items_per_group(None, 8, "tpu") == 8
    assert learning.items_per_group(False, 8, "gpu") is None
    assert learning.items_per_group(0, 8, "gpu") is None
    assert learning.items_per_group(True, 8, "cpu") == 8
    assert learning.items_per_group(3, 8, "cpu") == 3
    for value in (0, 2, True, False, "auto"):  # every explicit value still reads
        assert small_config(learning={"items_in_parallel": value}).learning.items_in_parallel \
            == value
    with pytest.raises(ConfigError, match="learning.items_in_parallel"):
        small_config(learning={"items_in_parallel": "fast"})
    with pytest.raises(ValueError, match="items_in_parallel"):
        ql.GridSpec(items_in_parallel=-1)


@pytest.mark.slow  # about 5 s on 2 cores: the vmapped block's compilation
def test_items_in_parallel_gives_the_same_numbers():
    inputs = driver.learning_inputs(small_config(), Peak())
    sequential = ql.learn_batch(*inputs)
    spec = ql.GridSpec(**{**inputs.spec.__dict__, "items_in_parallel": True})
    parallel = ql.learn_batch(spec, *inputs[1:])
    for a, b in zip(sequential, parallel, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
