"""PQN (parallel Q-learning) on the gymnax-style environments of ``mgap_jax.envs``.

A PureJaxRL-style example: the agent, the vectorized environments and the optimizer are pure
functions of arrays, and the whole of training is one ``jax.jit`` of a ``lax.scan`` over update
steps (collection, targets and gradient steps all inside the scan), ``jax.vmap``-ed over the
seeds, so that the seeds train side by side in one compiled call.

The algorithm is PQN (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning"):
no replay buffer and no target network; many environments step in parallel with an
epsilon-greedy policy of the current Q-network, the rollout of ``rollout`` steps is turned into
Q(lambda) targets with the network that collected it, and a few epochs of minibatch regression
on those targets follow. The Q-network is a small MLP with LayerNorm (the normalization PQN
relies on in place of a target network), kept as a pytree of arrays (no flax or haiku).

Random numbers are drawn per block: each update step splits its key once and draws the
exploration coins, the random actions and the environment keys of the whole rollout at once.

Run, e.g.::

    python scripts/pqn_agent.py --env pendulum --seeds 4
    python scripts/pqn_agent.py --env thermal-2d --seeds 4 --out pqn.json

and it prints, per seed, the greedy policy's result beside a uniformly random policy's, both
from the same fresh starts: on the pendulum (forces +-15 N, Case 1) the mean balance time
(decisions until the pendulum falls, capped at the episode's 1000), on the thermal problem the
success rate (a goal vertex reached within the episode) and the mean return. The thermal
problem is learned on the grid of AAG level 1 (50 m, 21 x 21 vertices, 168 steps an episode;
``--level`` picks a finer one, where a random walk of 2 m steps rarely finds the thermal).

Input normalization: the mean and deviation of the observations of the first rollout (taken
with epsilon 1, a random policy), kept fixed after it, with the result clipped to +-5.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass, replace
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

# ------------------------------------------------------------------------ hyperparameters


@dataclass(frozen=True)
class Config:
    """Hyperparameters of PQN.

    Attributes
    ----------
    total_steps : int
        Environment steps per seed (summed over the parallel environments).
    num_envs : int
        Environments stepped in parallel per seed.
    rollout : int
        Steps of each environment per update step.
    epochs, minibatches : int
        Passes over each rollout, and minibatches per pass.
    gamma, lam : float
        Discount and the lambda of the Q(lambda) returns (``lam = 0`` is one-step Q-learning).
    lr : float
        Adam learning rate (decayed linearly to zero over training).
    max_grad_norm : float
        Global gradient-norm clip.
    eps_start, eps_end, eps_fraction : float
        Epsilon-greedy exploration, annealed linearly from ``eps_start`` to ``eps_end`` over
        the first ``eps_fraction`` of training.
    hidden : tuple of int
        Widths of the hidden layers.
    """

    total_steps: int = 98_304
    num_envs: int = 32
    rollout: int = 32
    epochs: int = 2
    minibatches: int = 4
    gamma: float = 0.99
    lam: float = 0.65
    lr: float = 1e-3
    max_grad_norm: float = 10.0
    eps_start: float = 1.0
    eps_end: float = 0.02
    eps_fraction: float = 0.5
    hidden: tuple[int, ...] = (64, 64)

    @property
    def updates(self) -> int:
        """Update steps (rollouts) of the training."""
        return max(1, self.total_steps // (self.num_envs * self.rollout))


#: Settings of :func:`mgap_jax.envs.make` per environment (``--level`` overrides ``level``).
ENV_OPTIONS: dict[str, dict[str, Any]] = {"thermal-2d": {"level": 1}}

#: Per-environment defaults (``--total-steps`` and ``--num-envs`` override them).
DEFAULTS = {
    "pendulum": Config(),
    # the thermal reward is nearly path-independent inside the sink (Eq. 10.2 telescopes: the
    # sum of the proximity rewards to a goal is the same along any path), so that with a
    # discount near 1 the actions' values hardly differ; a shorter horizon makes heading for
    # the nearest goal found the clear best (the presets' tabular learner uses 0.7)
    "thermal-2d": Config(total_steps=65_536, rollout=8, gamma=0.8),
}


# ------------------------------------------------------------------------------ the network


def init_mlp(key: jax.Array, sizes: tuple[int, ...]) -> list[dict[str, jax.Array]]:
    """Parameters of an MLP with layer widths ``sizes`` (input first, output last).

    Parameters
    ----------
    key : jax.Array
        PRNG key.
    sizes : tuple of int
        ``(inputs, hidden..., outputs)``.

    Returns
    -------
    list of dict
        One ``{"w", "b"}`` per layer (LeCun-normal weights, biases uniform in
        ``+-1 / sqrt(fan_in)``), with LayerNorm scale ``"g"`` and offset ``"o"`` on the hidden
        layers.

    Notes
    -----
    The biases must not start at zero: a LayerNorm right after an affine map without offset
    is blind to the scale of its input (``LN(W x) = LN(W c x)`` for ``c > 0``), so with
    centred low-dimensional observations (a position on a grid) the network would start
    unable to tell the states along a ray from the centre apart.
    """
    layers = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, fan_in, fan_out) in enumerate(zip(keys, sizes[:-1], sizes[1:], strict=True)):
        k_w, k_b = jax.random.split(k)
        bound = 1.0 / math.sqrt(fan_in)
        layer = {
            "w": jax.random.normal(k_w, (fan_in, fan_out)) * bound,
            "b": jax.random.uniform(k_b, (fan_out,), minval=-bound, maxval=bound),
        }
        if i < len(sizes) - 2:
            layer["g"] = jnp.ones(fan_out)
            layer["o"] = jnp.zeros(fan_out)
        layers.append(layer)
    return layers


def q_values(layers: list[dict[str, jax.Array]], obs: jax.Array) -> jax.Array:
    """Q-values ``(..., actions)`` of the normalized observations ``obs`` ``(..., inputs)``.

    Each hidden layer is affine, LayerNorm, ReLU; the output layer is affine.
    """
    h = obs
    for layer in layers[:-1]:
        h = h @ layer["w"] + layer["b"]
        mean = h.mean(-1, keepdims=True)
        var = h.var(-1, keepdims=True)
        h = (h - mean) * jax.lax.rsqrt(var + 1e-5) * layer["g"] + layer["o"]
        h = jax.nn.relu(h)
    return h @ layers[-1]["w"] + layers[-1]["b"]


# ------------------------------------------------------------------------------- training


class Normalizer(NamedTuple):
    """Affine map of raw observations to the network's input: ``clip((obs - mean) / scale)``."""

    mean: jax.Array
    scale: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.clip((obs - self.mean) / self.scale, -5.0, 5.0)

    @classmethod
    def identity(cls, size: int) -> Normalizer:
        """The map that leaves ``size`` inputs as they are (up to the clip)."""
        return cls(mean=jnp.zeros(size), scale=jnp.ones(size))

    @classmethod
    def fit(cls, obs: jax.Array) -> Normalizer:
        """Mean and standard deviation of the observations ``obs`` ``(..., size)`` (a floor
        on the deviation keeps inputs that did not vary, e.g. a cart at rest, finite)."""
        seen = obs.reshape(-1, obs.shape[-1])
        mean = seen.mean(0)
        return cls(mean=mean, scale=jnp.maximum(seen.std(0), 1e-3 * (jnp.abs(mean) + 1.0)))


#: ``info`` entries that flag a terminal state (the first found is used).
TERMINAL_KEYS = ("terminated", "fallen", "goal")
#: ``info`` entries that flag a success (the first found is used).
SUCCESS_KEYS = ("success", "goal")


class Transition(NamedTuple):
    """One step of every environment of a rollout."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    terminal: jax.Array  # the episode ended in a terminal state (no bootstrap)
    done: jax.Array  # the episode ended (terminal or time limit): the next obs is a reset
    max_q: jax.Array  # max_a Q(obs, a) under the collecting network


def terminal_flag(done: jax.Array, info: dict[str, Any]) -> jax.Array:
    """Which episode ends are terminal states rather than time limits.

    Uses ``info["fallen"]`` (pendulum), ``info["goal"]`` (the grid problems: a goal reached)
    or ``info["terminated"]`` where the environment reports one, otherwise takes every end as
    terminal.
    """
    for name in TERMINAL_KEYS:
        if isinstance(info, dict) and name in info:
            return jnp.asarray(info[name], bool) & done
    return done


def lambda_returns(batch: Transition, last_max_q: jax.Array, gamma: float, lam: float):
    """Q(lambda) targets ``(T, N)`` of a rollout ``(T, N, ...)`` (Peng's Q(lambda) as in PQN).

    ``G_t = r_t + gamma (1 - terminal_t) [lam G_{t+1} + (1 - lam) max_a Q(s_{t+1}, a)]``, cut
    where an episode ends: after a time limit the next observation is a reset, so the bootstrap
    uses ``max_a Q(s_t, a)`` in place of the lost final observation.
    """
    next_max_q = jnp.concatenate([batch.max_q[1:], last_max_q[None]], axis=0)
    boot = jnp.where(batch.done, batch.max_q, next_max_q)

    def back(g_next, x):
        reward, terminal, done, q_boot = x
        mixed = jnp.where(done, q_boot, lam * g_next + (1.0 - lam) * q_boot)
        g = reward + gamma * (1.0 - terminal) * mixed
        return g, g

    xs = (batch.reward, batch.terminal.astype(batch.reward.dtype), batch.done, boot)
    # the return after the rollout's last step is unknown: start from its bootstrap
    _, returns = jax.lax.scan(back, last_max_q, xs, reverse=True)
    return returns


def make_train(env, env_params, config: Config):
    """The training function of PQN on ``env`` for one seed.

    Parameters
    ----------
    env, env_params
        A gymnax-style environment (``reset``, ``step`` with auto-reset, a discrete
        ``action_space``) and its parameters.
    config : Config
        Hyperparameters.

    Returns
    -------
    callable
        ``train(key) -> (layers, normalizer, metrics)``: pure, to be ``jax.jit``-ed (and
        ``jax.vmap``-ed over keys for several seeds). ``metrics`` holds one entry per update
        step: ``"loss"``, ``"epsilon"``, ``"reward"`` (mean reward per step of the rollout) and
        ``"episodes"`` (episodes ended in it).
    """
    n_actions = int(env.action_space(env_params).n)
    obs_shape = tuple(env.observation_space(env_params).shape)
    obs_dim = int(np.prod(obs_shape))
    n, t = config.num_envs, config.rollout
    updates = config.updates
    batch_size = n * t
    if batch_size % config.minibatches:
        raise ValueError("num_envs * rollout must be a multiple of minibatches")
    schedule = optax.linear_schedule(config.lr, 0.0, updates * config.epochs * config.minibatches)
    optimizer = optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm),
        optax.adam(schedule),
    )
    reset_many = jax.vmap(env.reset, in_axes=(0, None))
    step_many = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def flat(obs):
        return obs.reshape(obs.shape[: obs.ndim - len(obs_shape)] + (obs_dim,))

    def loss_fn(layers, norm, obs, action, target):
        q = q_values(layers, norm(obs))
        chosen = jnp.sum(q * jax.nn.one_hot(action, n_actions, dtype=q.dtype), -1)
        return 0.5 * jnp.mean((chosen - target) ** 2)

    def train(key):
        k_init, k_reset, k_loop = jax.random.split(key, 3)
        layers = init_mlp(k_init, (obs_dim, *config.hidden, n_actions))
        opt_state = optimizer.init(layers)
        obs, env_state = reset_many(jax.random.split(k_reset, n), env_params)
        eps_steps = max(1.0, config.eps_fraction * updates)

        def update(carry, x):
            layers, opt_state, norm, obs, env_state = carry
            index, k = x
            epsilon = config.eps_start + (config.eps_end - config.eps_start) * jnp.minimum(
                index / eps_steps, 1.0
            )
            # the random numbers of the whole block, drawn at once
            k_coin, k_rand, k_env, k_perm = jax.random.split(k, 4)
            coins = jax.random.uniform(k_coin, (t, n))
            random_actions = jax.random.randint(k_rand, (t, n), 0, n_actions)
            env_keys = jax.random.split(k_env, (t, n))

            def collect(carry, xs):
                obs, env_state = carry
                coin, random_action, keys = xs
                q = q_values(layers, norm(flat(obs)))
                action = jnp.where(coin < epsilon, random_action, jnp.argmax(q, -1))
                next_obs, env_state, reward, done, info = step_many(
                    keys, env_state, action, env_params
                )
                done = jnp.asarray(done, bool)
                item = Transition(
                    obs=flat(obs),
                    action=action,
                    reward=jnp.asarray(reward, jnp.float32),
                    terminal=terminal_flag(done, info),
                    done=done,
                    max_q=q.max(-1),
                )
                return (next_obs, env_state), item

            (obs, env_state), batch = jax.lax.scan(
                collect, (obs, env_state), (coins, random_actions, env_keys)
            )
            last_max_q = q_values(layers, norm(flat(obs))).max(-1)
            targets = lambda_returns(batch, last_max_q, config.gamma, config.lam)
            # the input normalization is fitted to the first rollout (a random policy's while
            # epsilon starts at 1) and kept from then on
            norm = jax.tree.map(
                lambda new, old: jnp.where(index == 0, new, old), Normalizer.fit(batch.obs), norm
            )

            data = (
                batch.obs.reshape(batch_size, obs_dim),
                batch.action.reshape(batch_size),
                jax.lax.stop_gradient(targets).reshape(batch_size),
            )

            def epoch(carry, k):
                def minibatch(carry, mb):
                    layers, opt_state = carry
                    loss, grads = jax.value_and_grad(loss_fn)(layers, norm, *mb)
                    change, opt_state = optimizer.update(grads, opt_state, layers)
                    return (optax.apply_updates(layers, change), opt_state), loss

                perm = jax.random.permutation(k, batch_size)
                mbs = jax.tree.map(
                    lambda a: a[perm].reshape(config.minibatches, -1, *a.shape[1:]), data
                )
                return jax.lax.scan(minibatch, carry, mbs)

            (layers, opt_state), losses = jax.lax.scan(
                epoch, (layers, opt_state), jax.random.split(k_perm, config.epochs)
            )
            metrics = {
                "loss": losses.mean(),
                "epsilon": epsilon,
                "reward": batch.reward.mean(),
                "episodes": batch.done.sum(),
            }
            return (layers, opt_state, norm, obs, env_state), metrics

        xs = (jnp.arange(updates, dtype=jnp.float32), jax.random.split(k_loop, updates))
        norm = Normalizer.identity(obs_dim)  # replaced by the first rollout's
        (layers, _, norm, _, _), metrics = jax.lax.scan(
            update, (layers, opt_state, norm, obs, env_state), xs
        )
        return layers, norm, metrics

    return train


# ----------------------------------------------------------------------------- evaluation


def make_evaluate(env, env_params, episodes: int, max_steps: int):
    """Greedy and random evaluation over the same ``episodes`` fresh starts.

    Both policies run side by side in one scan of ``max_steps`` steps (one compiled copy of
    the environment), each episode until its first end.

    Returns
    -------
    callable
        ``evaluate(key, layers, norm) -> {"greedy": dict, "random": dict}``, each a dict of
        per-episode arrays ``(episodes,)``: ``"length"`` (steps until the episode ended, capped
        at ``max_steps``), ``"terminal"`` (it ended in a terminal state), ``"return"``
        (undiscounted) and ``"success"`` (``info["success"]`` or ``info["goal"]`` at its end,
        where the environment reports one, else ``False``). The greedy policy takes the argmax
        of the Q-network, the random one uniformly random actions.
    """
    n_actions = int(env.action_space(env_params).n)
    obs_shape = tuple(env.observation_space(env_params).shape)
    obs_dim = int(np.prod(obs_shape))
    reset_many = jax.vmap(env.reset, in_axes=(0, None))
    step_many = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    both = 2 * episodes
    greedy = jnp.arange(both) < episodes  # the first half greedy, the second random

    def evaluate(key, layers, norm):
        k_reset, k_act, k_env = jax.random.split(key, 3)
        starts = jax.random.split(k_reset, episodes)
        obs, state = reset_many(jnp.concatenate([starts, starts]), env_params)
        random_actions = jax.random.randint(k_act, (max_steps, both), 0, n_actions)
        env_keys = jax.random.split(k_env, (max_steps, both))
        zeros = jnp.zeros(both)
        no = jnp.zeros(both, bool)

        def body(carry, xs):
            obs, state, alive, length, ret, terminal, success = carry
            random_action, keys = xs
            best = jnp.argmax(q_values(layers, norm(obs.reshape(both, obs_dim))), -1)
            action = jnp.where(greedy, best, random_action)
            obs, state, reward, done, info = step_many(keys, state, action, env_params)
            done = jnp.asarray(done, bool)
            ret = ret + jnp.where(alive, reward, 0.0)
            length = length + alive
            ends = alive & done
            terminal = terminal | (ends & terminal_flag(done, info))
            for name in SUCCESS_KEYS:
                if isinstance(info, dict) and name in info:
                    success = success | (ends & jnp.asarray(info[name], bool))
                    break
            alive = alive & ~done
            return (obs, state, alive, length, ret, terminal, success), None

        init = (obs, state, ~no, zeros.astype(jnp.int32), zeros, no, no)
        (_, _, _, length, ret, terminal, success), _ = jax.lax.scan(
            body, init, (random_actions, env_keys)
        )
        out = {"length": length, "terminal": terminal, "return": ret, "success": success}
        return {
            "greedy": {k: v[:episodes] for k, v in out.items()},
            "random": {k: v[episodes:] for k, v in out.items()},
        }

    return evaluate


# ----------------------------------------------------------------------------------- main


def make_env(name: str, **overrides):
    """``(env, env_params)`` of the environment ``name`` from :func:`mgap_jax.envs.make`, with
    the settings of :data:`ENV_OPTIONS` under ``overrides``."""
    from mgap_jax.envs import make

    return make(name, **{**ENV_OPTIONS.get(name, {}), **overrides})


def episode_limit(env_params, default: int = 1000) -> int:
    """The episode length of ``env_params`` (its or its ``physics``'s ``max_steps``), or
    ``default``."""
    for holder in (env_params, getattr(env_params, "physics", None)):
        for name in ("max_steps", "max_steps_in_episode"):
            value = getattr(holder, name, None)
            if isinstance(value, int):
                return value
    return default


def run(
    env_name: str = "pendulum",
    seeds: int = 4,
    total_steps: int | None = None,
    num_envs: int | None = None,
    eval_episodes: int = 64,
    seed: int = 0,
    prng: str = "unsafe_rbg",
    level: int | None = None,
) -> dict[str, Any]:
    """Train PQN on ``seeds`` seeds at once and evaluate greedy and random policies.

    Parameters
    ----------
    env_name : str
        ``"pendulum"`` or ``"thermal-2d"`` (any name :func:`mgap_jax.envs.make` knows).
    seeds : int
        Seeds trained side by side (``jax.vmap`` over their keys) in one compiled call.
    total_steps, num_envs : int, optional
        Override the environment's defaults (:data:`DEFAULTS`).
    eval_episodes : int
        Fresh starts per seed of each evaluation.
    seed : int
        Root seed.
    prng : str
        The PRNG implementation of the keys (:func:`jax.random.key`'s ``impl``): the default
        ``"unsafe_rbg"`` (XLA's random-bit generator) compiles the training about twice as fast
        on CPU as ``"threefry2x32"``, whose hash is unrolled into every random draw.
    level : int, optional
        The environment's ``level`` setting (the thermal problem's AAG level, whose grid the
        agent moves on; default :data:`ENV_OPTIONS`'s).

    Returns
    -------
    dict
        The configuration, ``train_seconds`` (wall time of the training call, compile
        included), the per-update ``loss`` of every seed and, per seed, the greedy and random
        evaluations (mean and median episode length, terminal rate, success rate, mean return).
    """
    options = {**ENV_OPTIONS.get(env_name, {}), **({} if level is None else {"level": level})}
    env, env_params = make_env(env_name, **options)
    config = DEFAULTS.get(env_name, Config())
    if total_steps is not None:
        config = replace(config, total_steps=total_steps)
    if num_envs is not None:
        config = replace(config, num_envs=num_envs)
    root = jax.random.key(seed, impl=prng)
    k_train, k_eval = jax.random.split(root)
    train_keys = jax.random.split(k_train, seeds)

    train = jax.jit(jax.vmap(make_train(env, env_params, config)))
    start = time.perf_counter()
    layers, norm, metrics = jax.block_until_ready(train(train_keys))
    train_seconds = time.perf_counter() - start

    max_steps = episode_limit(env_params)
    evaluate = make_evaluate(env, env_params, eval_episodes, max_steps)
    evaluation = jax.jit(jax.vmap(evaluate))(jax.random.split(k_eval, seeds), layers, norm)
    greedy, rand = evaluation["greedy"], evaluation["random"]

    def summary(ev, i):
        return {
            "mean_length": float(np.mean(ev["length"][i])),
            "median_length": float(np.median(ev["length"][i])),
            "terminal_rate": float(np.mean(ev["terminal"][i])),
            "success_rate": float(np.mean(ev["success"][i])),
            "mean_return": float(np.mean(ev["return"][i])),
        }

    loss = np.asarray(metrics["loss"])
    per_seed = [
        {"seed": i, "greedy": summary(greedy, i), "random": summary(rand, i),
         "final_loss": float(loss[i, -1])}
        for i in range(seeds)
    ]
    return {
        "env": env_name,
        "env_options": options,
        "config": {**asdict(config), "updates": config.updates},
        "seeds": seeds,
        "eval_episodes": eval_episodes,
        "max_steps": max_steps,
        "prng": prng,
        "train_seconds": train_seconds,
        "loss": loss.tolist(),
        "per_seed": per_seed,
    }


def balance_ratio(result: dict[str, Any]) -> float:
    """Median over seeds of greedy / random mean balance time (episode length)."""
    ratios = [s["greedy"]["mean_length"] / max(s["random"]["mean_length"], 1e-9)
              for s in result["per_seed"]]
    return float(np.median(ratios))


def report(result: dict[str, Any]) -> str:
    """A table of the per-seed results."""
    options = "".join(f", {k} {v}" for k, v in result.get("env_options", {}).items())
    lines = [f"PQN on {result['env']}{options}: {result['seeds']} seeds, "
             f"{result['config']['total_steps']} steps each, "
             f"{result['eval_episodes']} evaluation episodes per seed"]
    if result["env"] == "pendulum":
        lines.append("seed  greedy balance (steps)  random balance (steps)  ratio")
        for s in result["per_seed"]:
            g, r = s["greedy"]["mean_length"], s["random"]["mean_length"]
            lines.append(f"{s['seed']:>4}  {g:>22.1f}  {r:>22.1f}  {g / max(r, 1e-9):>5.1f}")
        lines.append(f"median ratio: {balance_ratio(result):.1f}  "
                     f"(balance capped at {result['max_steps']} steps)")
    else:
        lines.append("seed  greedy success  random success  greedy return  random return")
        for s in result["per_seed"]:
            g, r = s["greedy"], s["random"]
            lines.append(f"{s['seed']:>4}  {g['success_rate']:>14.2f}  "
                         f"{r['success_rate']:>14.2f}  {g['mean_return']:>13.2f}  "
                         f"{r['mean_return']:>13.2f}")
    lines.append(f"train seconds ({result['seeds']} seeds in one call, compile included): "
                 f"{result['train_seconds']:.1f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="pendulum", choices=sorted(DEFAULTS))
    parser.add_argument("--seeds", type=int, default=4, help="seeds trained at once (vmap)")
    parser.add_argument("--total-steps", type=int, default=None,
                        help="environment steps per seed (default: per environment)")
    parser.add_argument("--num-envs", type=int, default=None,
                        help="parallel environments per seed (default: per environment)")
    parser.add_argument("--eval-episodes", type=int, default=64,
                        help="fresh starts per seed of each evaluation")
    parser.add_argument("--seed", type=int, default=0, help="root seed")
    parser.add_argument("--prng", default="unsafe_rbg",
                        choices=["unsafe_rbg", "rbg", "threefry2x32"],
                        help="PRNG implementation of the keys")
    parser.add_argument("--level", type=int, default=None,
                        help="the environment's level (thermal: the AAG level of the grid, "
                        "default 1; pendulum: the force level of Table XI, default 1)")
    parser.add_argument("--out", default=None, help="write the results to this JSON file")
    args = parser.parse_args(argv)
    result = run(args.env, args.seeds, args.total_steps, args.num_envs, args.eval_episodes,
                 args.seed, args.prng, args.level)
    print(report(result))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    main()
