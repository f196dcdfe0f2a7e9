"""Climb rates over a batch of updraft parameters, in one vmap through the thermal environment.

The ``thermal-2d`` environment (``mgap_jax.envs.make``, the updraft model evaluated live inside
the step) is given a batch of parameters, one per convective velocity scale ``w*`` and mixing-
layer thickness ``zi``; one compiled ``vmap`` over them (and over a few random walkers each)
reports the peak vertical velocity at the thermal's centre, the mean vertical velocity met
along random walks of the grid, the share of steps in the uniform sink and the episodes that
reached the thermal's goal band.

Usage: ``python scripts/updraft_vmap.py [--steps 200] [--walkers 16]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np

import mgap_jax
from mgap_jax.envs import make, updraft

W_STAR = (1.5, 2.56, 3.5)  # m/s
ZI = (1000.0, 1401.0, 2000.0)  # m


def with_field(params, w_star: float, zi: float):
    """``params`` with the field's ``w*`` and ``zi`` replaced."""
    field = dataclasses.replace(params.physics.field, w_star=jnp.float32(w_star),
                                zi=jnp.float32(zi))
    return dataclasses.replace(params, physics=dataclasses.replace(params.physics, field=field))


def climb_rates(env, params, steps: int, walkers: int, key):
    """Per setting of the batch ``params``: the peak ``w`` at the first centre, the mean ``w``
    met by ``walkers`` random walks of ``steps`` steps, their share of sink steps and goals."""
    space = env.action_space(env.default_params)

    def one_setting(p, k):
        centre = p.physics.field.centres[0]
        point = jnp.concatenate([centre, p.physics.height[None]])
        peak = updraft.vertical_velocity(p.physics.field, point)

        def walk(kw):
            k0, k1 = jax.random.split(kw)
            _, state = env.reset(k0, p)

            def body(s, kk):
                ka, ks = jax.random.split(kk)
                _, s, _, _, info = env.step(ks, s, space.sample(ka), p)
                return s, (info["metric"], s.sink, info["goal"])

            _, (w, sink, goal) = jax.lax.scan(body, state, jax.random.split(k1, steps))
            return jnp.mean(w), jnp.mean(sink), jnp.sum(goal)

        w, sink, goals = jax.vmap(walk)(jax.random.split(k, walkers))
        return peak, jnp.mean(w), jnp.mean(sink), jnp.sum(goals)

    axes = jax.tree_util.tree_map(lambda _: 0, params)
    n = jax.tree_util.tree_leaves(params)[0].shape[0]
    return jax.jit(jax.vmap(one_setting, in_axes=(axes, 0)))(params, jax.random.split(key, n))


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="steps per random walk")
    parser.add_argument("--walkers", type=int, default=16, help="random walks per setting")
    args = parser.parse_args(argv)
    mgap_jax.configure()
    env, params = make("thermal-2d", physics="live", level=1)
    settings = list(itertools.product(W_STAR, ZI))
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs),
                                   *[with_field(params, w, z) for w, z in settings])
    peak, mean_w, sink, goals = (np.asarray(v) for v in climb_rates(
        env, batch, args.steps, args.walkers, jax.random.key(0)))
    print(f"thermal-2d at {float(params.physics.height):g} m, grid {params.shape}, "
          f"{args.walkers} random walks of {args.steps} steps per setting")
    print(f"{'w* (m/s)':>9} {'zi (m)':>8} {'peak w (m/s)':>13} {'mean w (m/s)':>13} "
          f"{'sink steps':>11} {'goals':>6}")
    rows = []
    for i, (w_star, zi) in enumerate(settings):
        print(f"{w_star:9.2f} {zi:8.0f} {peak[i]:13.3f} {mean_w[i]:13.3f} {sink[i]:11.2%} "
              f"{int(goals[i]):6d}")
        rows.append(dict(w_star=w_star, zi=zi, peak=float(peak[i]), mean_w=float(mean_w[i]),
                         sink=float(sink[i]), goals=int(goals[i])))
    return rows


if __name__ == "__main__":
    main()
