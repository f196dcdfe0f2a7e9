"""Results do not depend on the number of devices the runs are split over."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    import jax
    sys.path.insert(0, {tests!r})
    from conftest import BowlProblem, bowl_config
    from mgap_jax.runs import driver, sweep
    from mgap_jax.envs import PROBLEMS
    PROBLEMS["bowl"] = lambda raw: BowlProblem()
    config = bowl_config(budget={{"episodes": 200}}, pc={{"every": 100, "rollouts": 100}},
                         run={{"seeds": 4}})
    result = driver.run(config)
    rows = sweep.sweep(config, {{"learning.alpha": [0.01, 0.2]}}, 2).rows
    np.savez({out!r}, devices=len(jax.devices()),
             q=np.concatenate([r.q.reshape(4, -1) for r in result.regions], axis=1),
             success=result.final_success,
             rows=np.array([[r["episodes_used"], r["final_success"]] for r in rows]))
""")


def _run(tmp_path, devices: int):
    out = tmp_path / f"out{devices}.npz"
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "")
                        + f" --xla_force_host_platform_device_count={devices}").strip()
    env["MGAP_CACHE_DIR"] = ""
    tests = os.path.dirname(os.path.abspath(__file__))
    subprocess.run([sys.executable, "-c", SCRIPT.format(tests=tests, out=str(out))],
                   check=True, env=env, timeout=300)
    return np.load(out)


@pytest.mark.slow  # about 32 s on 2 cores
def test_one_and_two_devices_give_identical_runs_and_sweeps(tmp_path):
    one, two = _run(tmp_path, 1), _run(tmp_path, 2)
    assert int(one["devices"]) == 1 and int(two["devices"]) == 2
    np.testing.assert_array_equal(one["q"], two["q"])
    np.testing.assert_array_equal(one["success"], two["success"])
    np.testing.assert_array_equal(one["rows"], two["rows"])
