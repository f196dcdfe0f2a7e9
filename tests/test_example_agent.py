"""The PQN example agent (scripts/pqn_agent.py): its training is one compiled call of finite
losses, its Q(lambda) targets are right, and (slow) it learns the pendulum and the thermal
problem within its budget."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "pqn_agent.py"


def _load():
    spec = importlib.util.spec_from_file_location("pqn_agent", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while it loads
    spec.loader.exec_module(module)
    return module


pqn = _load()


def _scans(jaxpr):
    return [e for e in jaxpr.eqns if e.primitive.name == "scan"]


def test_lambda_returns_match_a_loop():
    rng = np.random.default_rng(0)
    t, n, gamma, lam = 7, 3, 0.9, 0.6
    reward = rng.normal(size=(t, n)).astype(np.float32)
    max_q = rng.normal(size=(t, n)).astype(np.float32)
    last = rng.normal(size=n).astype(np.float32)
    done = rng.random((t, n)) < 0.25
    terminal = done & (rng.random((t, n)) < 0.5)
    batch = pqn.Transition(obs=None, action=None, reward=jnp.asarray(reward),
                           terminal=jnp.asarray(terminal), done=jnp.asarray(done),
                           max_q=jnp.asarray(max_q))
    got = np.asarray(pqn.lambda_returns(batch, jnp.asarray(last), gamma, lam))
    want = np.zeros((t, n))
    for j in range(n):
        g = last[j]
        for i in reversed(range(t)):
            if done[i, j]:  # the next observation is a reset: bootstrap from this one's
                mixed = max_q[i, j]
            else:
                q_next = max_q[i + 1, j] if i + 1 < t else last[j]
                mixed = lam * g + (1 - lam) * q_next
            g = reward[i, j] + gamma * (0.0 if terminal[i, j] else mixed)
            want[i, j] = g
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


@pytest.mark.slow  # about 9 s on 2 cores
def test_training_is_one_compiled_call_of_finite_losses():
    env, params = pqn.make_env("pendulum")
    config = replace(pqn.Config(), total_steps=3 * 8 * 4, num_envs=8, rollout=4, epochs=1,
                     minibatches=2, hidden=(16,))
    assert config.updates == 3
    train = jax.vmap(pqn.make_train(env, params, config))
    keys = jax.random.split(jax.random.key(0, impl="unsafe_rbg"), 2)
    # the whole loop is one scan over the update steps (collection and updates inside it)
    outer = [e for e in _scans(jax.make_jaxpr(train)(keys).jaxpr) if e.params["length"] == 3]
    assert len(outer) == 1
    compiled = jax.jit(train)
    layers, norm, metrics = compiled(keys)
    assert compiled._cache_size() == 1
    assert metrics["loss"].shape == (2, 3)
    assert np.all(np.isfinite(np.asarray(metrics["loss"])))
    assert np.asarray(metrics["epsilon"])[0, 0] == pytest.approx(config.eps_start)
    assert [layer["w"].shape for layer in layers] == [(2, 4, 16), (2, 16, 2)]
    assert norm.mean.shape == norm.scale.shape == (2, 4)
    assert np.all(np.asarray(norm.scale) > 0)
    q = jax.vmap(pqn.q_values)(layers, jnp.zeros((2, 5, 4)))
    assert q.shape == (2, 5, 2) and np.all(np.isfinite(np.asarray(q)))


def _script(*args: str) -> str:
    env = {**os.environ, "MGAP_CACHE_DIR": ""}
    out = subprocess.run([sys.executable, str(SCRIPT), *args], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


@pytest.mark.slow  # about 17 s here (2 cores; 35 s under load): training 9-20 s, compile included
def test_pendulum_balances_five_times_longer_than_random(tmp_path):
    out = _script("--env", "pendulum", "--seeds", "4", "--out", str(tmp_path / "p.json"))
    assert "median ratio" in out
    result = json.loads((tmp_path / "p.json").read_text())
    assert len(result["per_seed"]) == 4
    assert result["eval_episodes"] == 64 and result["max_steps"] == 1000
    ratios = [s["greedy"]["mean_length"] / s["random"]["mean_length"]
              for s in result["per_seed"]]
    assert np.median(ratios) >= 5.0, ratios
    assert result["train_seconds"] <= 60.0, result["train_seconds"]


@pytest.mark.slow  # about 40 s here (2 cores): training 14-30 s, the rest compiling the evaluation
def test_thermal_beats_random_success_rate(tmp_path):
    _script("--env", "thermal-2d", "--seeds", "4", "--out", str(tmp_path / "t.json"))
    result = json.loads((tmp_path / "t.json").read_text())
    greedy = [s["greedy"]["success_rate"] for s in result["per_seed"]]
    random = [s["random"]["success_rate"] for s in result["per_seed"]]
    assert np.median(greedy) > np.median(random), (greedy, random)
