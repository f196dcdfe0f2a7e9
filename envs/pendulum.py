"""The inverted pendulum on a cart (Lampton 2009, Ch. VII), as physics and as a learning problem.

Physics (friction-free cart-pole, Table VI: cart ``M = 5 kg``, pole mass ``m = 1 kg`` at the end
of a massless pole of length ``l = 5 m``, ``g = 9.81 m/s^2``). The state is
``(x, x_d, theta, theta_d)`` in SI units (m, m/s, rad, rad/s), ``theta`` measured from upright,
and the action is a horizontal force ``F`` (N) on the cart, held for the decision interval
``dt`` (sampled-data control). Eq. 7.1 as given by SPEC-ENVS 6.1 (the printed cart equation has a
sign slip in the ``theta_d^2`` term; this is the form consistent with the angular equation, both
follow from the Lagrangian of a point mass on a massless pole)::

    theta_dd = ((M + m) g sin(theta) - cos(theta) (F + m l theta_d^2 sin(theta)))
               / (l (M + m sin^2(theta)))
    x_dd     = (F + m l theta_d^2 sin(theta) - m g sin(theta) cos(theta)) / (M + m sin^2(theta))

integrated with the classical fourth-order Runge-Kutta method over ``substeps`` equal sub-steps
of one decision interval. With ``F = 0`` the energy
``E = (M + m) x_d^2 / 2 + m l cos(theta) x_d theta_d + m l^2 theta_d^2 / 2 + m g l cos(theta)``
and the horizontal momentum ``(M + m) x_d + m l cos(theta) theta_d`` are conserved. Linearized
about upright, ``theta_dd = ((M + m) g theta - F) / (M l)``: the unforced pendulum falls away at
the rate ``sqrt((M + m) g / (M l)) = 1.534 1/s`` and a constant force ``F`` holds it at
``theta = F / ((M + m) g)`` (14.6 deg for 15 N).

The gymnax-style environment (:func:`reset`, :func:`step`, parameters in :class:`PendulumParams`)
is Case 1 of the dissertation: reward of Table VII, episode ended when ``|theta| > fall_angle``
or after ``max_steps`` decisions. The learning problems are built by :func:`problem` on
:mod:`mgap_jax.core.quantized`: the learning coordinates are ``(theta, theta_d)`` in degrees and
degrees per second, the units of Tables VII, XI and XII; the cart states are simulated but are not
learning states.

- Case 1, ``pendulum-q`` (Tables VII, VIII): one level, actions +-15 N, quantization 1 deg and
  1 deg/s, goal ``|theta| <= goal_angle`` (2 deg), outer region ``|theta| <= fall_angle``.
- Case 2, ``pendulum`` (Tables XI, XII): three levels with the actions and quantizations of
  Table XI. The goal of level ``j`` is the band ``|theta_d + s_j theta| <= w_j`` of Table XII; the
  outer region of level 1 is ``|theta| <= fall_angle`` and that of level ``j > 1`` is the outer
  region of level ``j - 1`` intersected with band ``j - 1`` ("the linear equations describing the
  goal region for the first level ... now act as the outer bounds for the second level"). The
  band ``theta_d + s theta`` is, to first order, ``s`` times the angle ``1 / s`` seconds ahead
  (about one decision interval), so the bands ask for ``|theta| <= 0.86, 0.43, 0.14`` deg one
  step ahead.

Decisions (documented where the dissertation is silent):

- ``theta_dot_limit`` (50 deg/s) is the storage extent of the ``theta_d`` axis; states beyond it
  are stored at the edge vertex. With +-15 N the level-1 pendulum can only be caught inside
  ``|theta_d + 1.534 theta| < 1.534 * 14.6 = 22.4`` deg/s (linearized, bang-bang), so within
  ``|theta| <= 12`` deg nothing faster than about 41 deg/s can be saved and nothing slower than
  50 deg/s is clamped. The nesting of the bands is checked over the reachable box
  ``|theta| <= fall_angle``, ``|theta_d| <= theta_dot_limit``: band 2 of Table XII stays inside
  band 1 there up to ``theta_dot_limit = 60.5`` deg/s (over the whole of ``|theta| <= 12`` deg it
  does not: the two bands have different slopes).
- Episodes start with the cart at rest at ``x = 0`` and, on every level, uniformly inside the
  level's outer region cut to ``|theta_d| <= start_theta_dot`` (10 deg/s, the speeds the
  dissertation's controllers reach): level 1 with ``theta`` uniform in ``|theta| <= 12`` deg and
  ``theta_d`` uniform in +-10 deg/s; a finer level with ``theta`` uniform over the region's
  extent, then ``theta_d`` uniform over the band's interval at that ``theta``
  (:meth:`mgap_jax.core.quantized.Polyhedron.sample`). Inside a band, faster states are only
  crossed in transit (band 1 is 1.7 deg wide in ``theta``: at 10 deg/s it is crossed in three
  decisions, faster than +-5 N can turn the pendulum round), so starting finer levels there
  spends their episodes on one-step falls: measured over 8 seeds, starting level 2 and 3
  anywhere in their band (``|theta_d| <= 50``) gives a median ``max |theta|`` after 5 s of
  0.45 deg instead of 0.07.
- RK4 with ``substeps = 2`` (25 ms): its error over one decision interval is about ``1e-9`` of
  the state, far below the quantization.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.config import ConfigError, check, from_mapping, to_mapping
from mgap_jax.core import quantized
from mgap_jax.core.problem import problem_section

NAMES = ("pendulum", "pendulum-q")

# Table IX: the initial condition of the evaluation simulations (m, m/s, deg, deg/s).
TABLE_IX_START = {"x": 0.0, "x_dot": 0.0, "theta": 0.5, "theta_dot": 0.0}


# ------------------------------------------------------------------------------------- physics


@dataclass(frozen=True)
class PendulumParams:
    """Parameters of the cart-pole and of the Case-1 environment (SI units, angles in radians).

    A pytree: the float fields are leaves (so they can be traced or batched), ``substeps`` and
    ``max_steps`` are static.
    """

    cart_mass: float = 5.0  # M (kg), Table VI
    pole_mass: float = 1.0  # m (kg)
    length: float = 5.0  # l (m)
    gravity: float = 9.81  # g (m/s^2)
    dt: float = 0.05  # decision interval (s), Table VIII
    fall_angle: float = math.radians(12.0)  # |theta| beyond it ends an episode (Table VII)
    goal_angle: float = math.radians(2.0)  # |theta| within it earns +1 (Table VII)
    start_theta_dot: float = math.radians(10.0)  # reset draws |theta_d| uniform within it
    substeps: int = 2  # RK4 sub-steps per decision interval
    max_steps: int = 1000  # decisions per episode (50 s, Table VIII)


jax.tree_util.register_dataclass(
    PendulumParams,
    data_fields=[
        "cart_mass",
        "pole_mass",
        "length",
        "gravity",
        "dt",
        "fall_angle",
        "goal_angle",
        "start_theta_dot",
    ],
    meta_fields=["substeps", "max_steps"],
)


def derivatives(state: jax.Array, force, params: PendulumParams) -> jax.Array:
    """Time derivative of ``state`` ``(..., 4)`` under the force ``force`` (N), Eq. 7.1.

    Args:
      state: ``(..., 4)`` ``(x, x_d, theta, theta_d)`` in m, m/s, rad, rad/s.
      force: the horizontal force on the cart, broadcastable to ``state[..., 0]``.
      params: the cart-pole's masses, length and gravity.

    Returns:
      ``(..., 4)`` ``(x_d, x_dd, theta_d, theta_dd)``.
    """
    big_m, m, length, g = params.cart_mass, params.pole_mass, params.length, params.gravity
    x_dot, theta, theta_dot = state[..., 1], state[..., 2], state[..., 3]
    sin, cos = jnp.sin(theta), jnp.cos(theta)
    push = force + m * length * theta_dot**2 * sin  # F + m l theta_d^2 sin(theta)
    denominator = big_m + m * sin**2
    x_dd = (push - m * g * sin * cos) / denominator
    theta_dd = ((big_m + m) * g * sin - cos * push) / (length * denominator)
    return jnp.stack([x_dot, x_dd, theta_dot, theta_dd], axis=-1)


def rk4_step(
    state: jax.Array,
    force,
    params: PendulumParams,
    dt: float | None = None,
    substeps: int | None = None,
) -> jax.Array:
    """The state after ``dt`` seconds with ``force`` held: ``substeps`` classical RK4 steps.

    Works on any leading batch shape of ``state`` ``(..., 4)``; ``force`` broadcasts against
    ``state[..., 0]``. ``dt`` and ``substeps`` default to the parameters' (0.05 s, 2). The local
    error of RK4 is ``O(h^5)``: with the pendulum's fastest rate 1.53 1/s, ``h = 25 ms`` gives a
    relative error of about ``1e-9`` per decision interval near upright.
    """
    dt = params.dt if dt is None else dt
    substeps = params.substeps if substeps is None else substeps
    h = dt / substeps
    force = jnp.asarray(force, state.dtype)

    def one(_, s):
        k1 = derivatives(s, force, params)
        k2 = derivatives(s + 0.5 * h * k1, force, params)
        k3 = derivatives(s + 0.5 * h * k2, force, params)
        k4 = derivatives(s + h * k3, force, params)
        return s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    return jax.lax.fori_loop(0, substeps, one, state, unroll=True)


def energy(state: jax.Array, params: PendulumParams) -> jax.Array:
    """Total mechanical energy (J) of ``state`` ``(..., 4)``: kinetic of cart and bob plus the
    bob's potential ``m g l cos(theta)`` (conserved when ``F = 0``)."""
    big_m, m, length, g = params.cart_mass, params.pole_mass, params.length, params.gravity
    x_dot, theta, theta_dot = state[..., 1], state[..., 2], state[..., 3]
    kinetic = (
        0.5 * (big_m + m) * x_dot**2
        + m * length * jnp.cos(theta) * x_dot * theta_dot
        + 0.5 * m * length**2 * theta_dot**2
    )
    return kinetic + m * g * length * jnp.cos(theta)


def growth_rate(params: PendulumParams) -> float:
    """The unstable eigenvalue ``sqrt((M + m) g / (M l))`` (1/s) of the linearized, unforced
    angular equation ``theta_dd = (M + m) g theta / (M l)``."""
    return math.sqrt(
        (params.cart_mass + params.pole_mass) * params.gravity / (params.cart_mass * params.length)
    )


# ------------------------------------------------------------------- gymnax-style environment


class PendulumState(NamedTuple):
    """Environment state: the physical state ``(4,)`` and the decisions taken so far."""

    physics: jax.Array
    time: jax.Array


def reset(key: jax.Array, params: PendulumParams) -> tuple[jax.Array, PendulumState]:
    """A random initial state: ``theta`` uniform in ``|theta| <= fall_angle``, ``theta_d``
    uniform in ``|theta_d| <= start_theta_dot``, the cart at rest at ``x = 0``.

    Returns:
      ``(observation, state)``; the observation is the physical state ``(4,)``.
    """
    u = jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0)
    zero = jnp.zeros((), u.dtype)
    physics = jnp.stack([zero, zero, u[0] * params.fall_angle, u[1] * params.start_theta_dot])
    state = PendulumState(physics=physics, time=jnp.int32(0))
    return physics, state


def fallen(physics: jax.Array, params: PendulumParams) -> jax.Array:
    """``|theta| > fall_angle``: the pendulum has fallen (the episode ends, Table VII)."""
    return jnp.abs(physics[..., 2]) > params.fall_angle


def case1_reward(physics: jax.Array, params: PendulumParams) -> jax.Array:
    """Table VII: +1 if ``|theta| <= goal_angle``, 0 up to ``fall_angle``, -1 beyond."""
    angle = jnp.abs(physics[..., 2])
    return jnp.where(
        angle > params.fall_angle, -1.0, jnp.where(angle <= params.goal_angle, 1.0, 0.0)
    )


def step(key: jax.Array, state: PendulumState, action, params: PendulumParams):
    """One decision interval with the force ``action`` (N) held (``key`` is unused: the
    dynamics are deterministic).

    Returns:
      ``(observation, state, reward, done, info)`` as gymnax: the new physical state, the new
      :class:`PendulumState`, the reward of Table VII at the new state, whether the episode
      ended (fallen or ``max_steps`` reached) and ``{"fallen": ...}``.
    """
    del key
    physics = rk4_step(state.physics, action, params)
    time = state.time + 1
    down = fallen(physics, params)
    done = down | (time >= params.max_steps)
    new = PendulumState(physics=physics, time=time)
    return physics, new, case1_reward(physics, params), done, {"fallen": down}


# ------------------------------------------------------------------------- the configuration


@dataclass(frozen=True)
class PendulumConfig:
    """The ``[problem]`` keys of the pendulum (units: s, deg, deg/s, kg, m, N).

    ``actions``, ``quantization`` and ``bands`` are parallel lists, one entry per level: the
    forces of the level (Table XI), its quantization ``(theta, theta_d)`` and its goal band
    ``(s, w)`` meaning ``|theta_d + s theta| <= w`` (Table XII). ``bands = []`` with one level is
    Case 1, whose goal is ``|theta| <= goal_angle`` (Table VII).
    """

    dt: float = field(default=0.05, metadata=check(lambda v: v > 0, "a positive interval in s"))
    substeps: int = field(default=2, metadata=check(lambda v: v >= 1, "an integer >= 1"))
    episode_seconds: float = field(
        default=50.0, metadata=check(lambda v: v > 0, "a positive duration in s")
    )
    fall_angle: float = field(
        default=12.0, metadata=check(lambda v: 0 < v < 90, "an angle in (0, 90) deg")
    )
    goal_angle: float = field(
        default=2.0, metadata=check(lambda v: v > 0, "a positive angle in deg")
    )
    theta_dot_limit: float = field(
        default=50.0, metadata=check(lambda v: v > 0, "a positive angular rate in deg/s")
    )
    start_theta_dot: float = field(
        default=10.0, metadata=check(lambda v: v >= 0, "an angular rate >= 0 in deg/s")
    )
    cart_mass: float = field(default=5.0, metadata=check(lambda v: v > 0, "a positive mass"))
    pole_mass: float = field(default=1.0, metadata=check(lambda v: v > 0, "a positive mass"))
    length: float = field(default=5.0, metadata=check(lambda v: v > 0, "a positive length"))
    gravity: float = field(default=9.81, metadata=check(lambda v: v > 0, "a positive gravity"))
    actions: tuple[tuple[float, ...], ...] = ((-15.0, 15.0), (-5.0, 5.0), (-1.0, 1.0))
    quantization: tuple[tuple[float, float], ...] = ((1.0, 1.0), (0.2, 0.2), (0.04, 0.04))
    bands: tuple[tuple[float, float], ...] = ((23.3, 20.0), (20.0, 8.6), (20.7, 2.9))

    def __post_init__(self) -> None:
        levels = len(self.actions)
        if levels == 0:
            raise ConfigError("problem.actions: expected one list of forces per level, got none")
        for j, forces in enumerate(self.actions):
            if len(forces) == 0:
                raise ConfigError(
                    f"problem.actions[{j}]: expected a non-empty list of forces "
                    f"in N (level {j + 1}), got []"
                )
        if len(self.quantization) != levels:
            raise ConfigError(
                f"problem.quantization: expected one [theta, theta_d] spacing per "
                f"level ({levels}, as problem.actions), got {len(self.quantization)}"
            )
        for j, spacing in enumerate(self.quantization):
            if not all(h > 0 for h in spacing):
                raise ConfigError(
                    f"problem.quantization[{j}]: expected positive spacings "
                    f"[theta deg, theta_d deg/s], got {list(spacing)}"
                )
        if len(self.bands) == 0 and levels != 1:
            raise ConfigError(
                f"problem.bands: expected one band [s, w] per level ({levels}); "
                "only a single level (Case 1) may have none"
            )
        if len(self.bands) not in (0, levels):
            raise ConfigError(
                f"problem.bands: expected one band [s, w] per level ({levels}, as "
                f"problem.actions), got {len(self.bands)}"
            )
        for j, (_, width) in enumerate(self.bands):
            if not width > 0:
                raise ConfigError(
                    f"problem.bands[{j}]: expected a positive half-width w, got {width!r}"
                )
        if not self.goal_angle < self.fall_angle:
            raise ConfigError(
                f"problem.goal_angle: expected an angle below fall_angle "
                f"({self.fall_angle:g} deg), got {self.goal_angle:g}"
            )
        decisions = self.episode_seconds / self.dt
        if abs(decisions - round(decisions)) > 1e-6 * max(1.0, decisions):
            raise ConfigError(
                f"problem.episode_seconds: expected a whole number of decision "
                f"intervals of {self.dt:g} s, got {self.episode_seconds:g} s"
            )
        self._check_nesting()

    @property
    def levels(self) -> int:
        return len(self.actions)

    @property
    def max_steps(self) -> int:
        """Decisions per episode (1000 for 50 s of 0.05 s)."""
        return int(round(self.episode_seconds / self.dt))

    def reach(self) -> quantized.Polyhedron:
        """The states a pendulum can be in: ``|theta| <= fall_angle``,
        ``|theta_d| <= theta_dot_limit`` (learning coordinates, deg and deg/s)."""
        return quantized.Polyhedron.box(
            (-self.fall_angle, -self.theta_dot_limit), (self.fall_angle, self.theta_dot_limit)
        )

    def band(self, j: int) -> quantized.Polyhedron:
        """The goal band of level ``j`` (from 0): ``|theta_d + s theta| <= w``."""
        slope, width = self.bands[j]
        return quantized.Polyhedron.strip((slope, 1.0), 0.0, width)

    def _check_nesting(self) -> None:
        reach = self.reach()
        for j in range(1, len(self.bands)):
            inner = self.band(j).intersect(reach)
            slope, width = self.bands[j - 1]
            low, high = inner.support((slope, 1.0))
            if low < -width - 1e-9 or high > width + 1e-9:
                extreme = high if high > width else low
                s_in, w_in = self.bands[j]
                raise ConfigError(
                    f"problem.bands[{j}]: the band of level {j + 1}, |theta_d + {s_in:g} theta| "
                    f"<= {w_in:g}, is not inside the band of level {j}, |theta_d + {slope:g} "
                    f"theta| <= {width:g}, where |theta| <= {self.fall_angle:g} deg and "
                    f"|theta_d| <= {self.theta_dot_limit:g} deg/s (theta_d + {slope:g} theta "
                    f"reaches {extreme:.3g} there)"
                )

    def params(self) -> PendulumParams:
        """The physical and Case-1 environment parameters in SI units."""
        return PendulumParams(
            cart_mass=self.cart_mass,
            pole_mass=self.pole_mass,
            length=self.length,
            gravity=self.gravity,
            dt=self.dt,
            fall_angle=math.radians(self.fall_angle),
            goal_angle=math.radians(self.goal_angle),
            start_theta_dot=math.radians(self.start_theta_dot),
            substeps=self.substeps,
            max_steps=self.max_steps,
        )


#: Case 1 of Ch. VII.C (``pendulum-q``): Q-learning on one level, goal |theta| <= 2 deg.
CASE1_DEFAULTS = {"actions": [[-15.0, 15.0]], "quantization": [[1.0, 1.0]], "bands": []}


def config_from(raw: Mapping[str, Any]) -> PendulumConfig:
    """The configuration from a ``[problem]`` table; ``name = "pendulum-q"`` changes the
    defaults of ``actions``, ``quantization`` and ``bands`` to Case 1's."""
    name = raw.get("name", "pendulum")
    if name not in NAMES:
        raise ConfigError(f"problem.name: expected one of {', '.join(NAMES)}, got {name!r}")
    data = problem_section(raw)
    if name == "pendulum-q":
        data = {**CASE1_DEFAULTS, **data}
    return from_mapping(PendulumConfig, data, "problem")


# ---------------------------------------------------------------------- the learning problem


def learning_coordinates(physics: jax.Array) -> jax.Array:
    """``(theta, theta_d)`` in deg and deg/s from the physical state ``(..., 4)``."""
    return jnp.rad2deg(physics[..., 2:4])


def state_from_coordinates(coordinates: jax.Array) -> jax.Array:
    """A physical state at rest in the cart coordinates, with ``(theta, theta_d)`` given in
    deg and deg/s."""
    angles = jnp.deg2rad(coordinates)
    zero = jnp.zeros_like(angles[..., 0])
    return jnp.stack([zero, zero, angles[..., 0], angles[..., 1]], axis=-1)


def observe(physics: jax.Array) -> dict[str, jax.Array]:
    """What the time histories show: angles in degrees, cart states in SI."""
    return {
        "theta": jnp.rad2deg(physics[..., 2]),
        "theta_dot": jnp.rad2deg(physics[..., 3]),
        "x": physics[..., 0],
        "x_dot": physics[..., 1],
    }


def quantization_levels(config: PendulumConfig) -> tuple[quantized.Level, ...]:
    """The levels of the learning problem (see the module docstring)."""
    slow = quantized.Polyhedron.box(
        (-config.fall_angle, -config.start_theta_dot), (config.fall_angle, config.start_theta_dot)
    )
    outer = quantized.Polyhedron.box(
        (-config.fall_angle, -math.inf), (config.fall_angle, math.inf)
    )
    out = []
    for j, (forces, spacing) in enumerate(zip(config.actions, config.quantization, strict=True)):
        if config.bands:
            goal = config.band(j)
        else:
            goal = quantized.Polyhedron.box(
                (-config.goal_angle, -math.inf), (config.goal_angle, math.inf)
            )
        if j > 0:
            outer = outer.intersect(config.band(j - 1))
        start = outer.intersect(slow)
        out.append(
            quantized.Level(
                actions=tuple(float(f) for f in forces),
                spacing=tuple(float(h) for h in spacing),
                goal=goal,
                outer=outer,
                start=start,
            )
        )
    return tuple(out)


def problem(config: PendulumConfig, name: str | None = None) -> quantized.QuantizedProblem:
    """The quantized learning problem of ``config``; ``name`` defaults to "pendulum", or
    "pendulum-q" for a configuration without bands (Case 1)."""
    params = config.params()
    if name is None:
        name = "pendulum" if config.bands else "pendulum-q"

    def advance(physics, force):
        return rk4_step(physics, force, params)

    return quantized.QuantizedProblem(
        name=name,
        step=advance,
        coordinates=learning_coordinates,
        initial_state=state_from_coordinates,
        observe=observe,
        extent=config.reach(),
        levels=quantization_levels(config),
        max_steps=config.max_steps,
        dt=config.dt,
        coordinate_names=("theta", "theta_dot"),
        coordinate_units=("deg", "deg/s"),
        action_name="force",
        action_unit="N",
        config={"name": name, **to_mapping(config)},
    )


def build(raw: Mapping[str, Any]) -> quantized.QuantizedProblem:
    """The pendulum problem from its ``[problem]`` table (``name`` "pendulum" or
    "pendulum-q")."""
    config = config_from(raw)
    return problem(config, name=raw.get("name", "pendulum"))


def table_ix_state() -> np.ndarray:
    """The initial condition of Table IX as a physical state ``(4,)`` (SI units)."""
    return np.array(
        [
            TABLE_IX_START["x"],
            TABLE_IX_START["x_dot"],
            math.radians(TABLE_IX_START["theta"]),
            math.radians(TABLE_IX_START["theta_dot"]),
        ]
    )


def evaluation_metrics(trajectory: quantized.Trajectory, after: float = 5.0) -> dict[str, Any]:
    """Per run: whether and when it fell, and the largest ``|theta|`` and ``|theta_d|`` (deg,
    deg/s) from ``after`` seconds on (``inf`` for a run that fell)."""
    return {
        "fell": np.asarray(trajectory.fell).tolist(),
        "fall_time": np.asarray(trajectory.fall_time).tolist(),
        f"max_abs_theta_deg_after_{after:g}s": quantized.max_abs_after(
            trajectory, "theta", after
        ).tolist(),
        f"max_abs_theta_dot_deg_after_{after:g}s": quantized.max_abs_after(
            trajectory, "theta_dot", after
        ).tolist(),
    }
