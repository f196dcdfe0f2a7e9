"""Tests of envs/batched.py (the panel methods' executor) on a known function, a batched
matrix-vector product with small integer entries (exact in floating point, so that every path
must give the direct product bit for bit): chunk sizes that do not divide the batch, empty and
single batches, the order, the fallback, the traced path, several devices and the in-flight
limit."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.envs import batched

N = 5


def _inputs(total: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    a = rng.integers(-4, 5, (total, N, N)).astype(np.float32)
    v = rng.integers(-4, 5, (total, N)).astype(np.float32)
    return a, v


def _product(a, v):
    return {"y": jnp.einsum("cij,cj->ci", a, v), "norm": jnp.sum(jnp.abs(v), axis=-1)}


@jax.jit
def _core(a, v):
    """The product, and every row settled."""
    return _product(a, v), jnp.ones(a.shape[0], bool)


@jax.jit
def _unsettled_core(a, v):
    """Wrong (zero) results for the rows whose vector starts negative, reported unsettled."""
    out = _product(a, v)
    bad = v[:, 0] < 0
    return jax.tree_util.tree_map(
        lambda x: jnp.where(bad.reshape((-1,) + (1,) * (x.ndim - 1)), 0.0, x), out), ~bad


def _want(a, v):
    return {"y": np.einsum("cij,cj->ci", a, v), "norm": np.sum(np.abs(v), axis=-1)}


def _equal(got, want):
    assert set(got) == set(want)
    for k in want:
        assert got[k].shape == want[k].shape, k
        np.testing.assert_array_equal(np.asarray(got[k]), want[k], err_msg=k)


# --------------------------------------------------------------------------- sizes


def test_chunk_size_and_padding():
    assert batched.chunk_size(128, 1000) == 128
    assert batched.chunk_size(128, 128) == 128
    assert batched.chunk_size(128, 1) == batched.MIN_CHUNK
    assert batched.chunk_size(128, 0) == batched.MIN_CHUNK
    assert batched.chunk_size(128, 9) == 16
    assert batched.chunk_size(128, 100) == 128
    assert batched.chunk_size(4, 2) == 4  # never above the requested chunk
    assert batched.chunk_size(np.int64(16), 40) == 16
    for bad in (0, -1, True, 2.5, "8"):
        with pytest.raises(ValueError, match="^chunk: expected a positive integer"):
            batched.chunk_size(bad, 10)
    rows = np.arange(3 * 2).reshape(3, 2)
    padded = batched.pad_rows(rows)
    assert padded.shape == (8, 2)
    np.testing.assert_array_equal(padded[:3], rows)
    np.testing.assert_array_equal(padded[3:], np.repeat(rows[:1], 5, axis=0))
    assert batched.pad_rows(np.zeros((9, 1))).shape == (16, 1)
    assert batched.pad_rows(np.zeros((16, 1))).shape == (16, 1)


@pytest.mark.parametrize("total", [0, 1, 7, 8, 13, 37])
@pytest.mark.parametrize("chunk", [4, 8])
def test_the_same_as_the_direct_product(total, chunk):
    a, v = _inputs(total)
    size = batched.chunk_size(chunk, total)
    got = batched.run(_core, (a, v), size)
    assert all(isinstance(x, np.ndarray) for x in got.values())
    _equal(got, _want(a, v))
    assert got["y"].dtype == np.float32


def test_an_empty_batch_runs_nothing():
    calls = []

    def core(a, v):
        calls.append(a.shape)
        return _core(a, v)

    a, v = _inputs(0)
    got = batched.run(core, (a, v), 8)
    assert got["y"].shape == (0, N) and got["norm"].shape == (0,)
    assert got["y"].dtype == np.float32
    assert calls == [(8, N, N)]  # traced once by jax.eval_shape for the shapes, not run


def test_the_chunks_are_padded_with_a_real_row():
    seen = []

    def core(a, v):
        seen.append(np.asarray(v))
        return _core(a, v)

    a, v = _inputs(10, seed=1)
    batched.run(core, (a, v), 8)
    assert [s.shape for s in seen] == [(8, N), (8, N)]
    np.testing.assert_array_equal(seen[1][:2], v[8:])
    np.testing.assert_array_equal(seen[1][2:], np.repeat(v[8:9], 6, axis=0))


def test_the_order_is_undone():
    a, v = _inputs(19, seed=2)
    order = np.random.default_rng(0).permutation(19)
    seen = []

    def core(a_chunk, v_chunk):
        seen.append(np.asarray(v_chunk))
        return _core(a_chunk, v_chunk)

    got = batched.run(core, (a, v), 8, order=order)
    _equal(got, _want(a, v))
    np.testing.assert_array_equal(seen[0], v[order[:8]])  # run in the given order


# --------------------------------------------------------------------------- fallback


def test_unsettled_rows_go_to_the_fallback():
    a, v = _inputs(29, seed=3)
    calls = []

    def fallback(a_rows, v_rows):
        calls.append(len(v_rows))
        return _core(a_rows, v_rows)

    got = batched.run(_unsettled_core, (a, v), 8, fallback=fallback, concurrent=True)
    _equal(got, _want(a, v))
    failed = [int(np.sum(v[i:i + 8, 0] < 0)) for i in range(0, 29, 8)]
    expected = [max(batched.MIN_CHUNK, 1 << (f - 1).bit_length()) for f in failed if f]
    assert calls == expected  # one call per chunk with failures, padded to a bucket
    # without a fallback, the core's results stand
    got = batched.run(_unsettled_core, (a, v), 8)
    bad = v[:, 0] < 0
    np.testing.assert_array_equal(got["y"][bad], 0.0)
    np.testing.assert_array_equal(got["y"][~bad], _want(a, v)["y"][~bad])


def test_traced_inputs_give_the_same_results():
    a, v = _inputs(21, seed=4)
    f = jax.jit(lambda a, v: batched.run(_core, (a, v), 8))
    got = f(a, v)
    assert all(isinstance(x, jax.Array) for x in got.values())
    _equal(got, _want(a, v))
    # traced, the mask cannot be read on the host: the core's results stand
    g = jax.jit(lambda a, v: batched.run(_unsettled_core, (a, v), 8, fallback=_core))
    np.testing.assert_array_equal(np.asarray(g(a, v)["y"])[v[:, 0] < 0], 0.0)


# --------------------------------------------------------------------------- in flight


def _record(monkeypatch, total: int, size: int, **options):
    """Run a core that counts the calls dispatched and a fallback that is called, for every
    chunk (no row settles), when that chunk's results are read back: for each chunk, the calls
    dispatched by the time it was read. The sharded calls are counted by wrapping
    :func:`batched.sharded` (its core runs compiled, without Python)."""
    a, v = _inputs(total, seed=5)
    events = []

    def core(a_chunk, v_chunk):
        if not isinstance(a_chunk, jax.core.Tracer):  # called, not traced for shard_map
            events.append("call")
        out, _ = _core(a_chunk, v_chunk)
        return out, jnp.zeros(a_chunk.shape[0], bool)

    def fallback(a_rows, v_rows):
        events.append("read")
        return _core(a_rows, v_rows)

    original = batched.sharded

    def counting(*args, **kwargs):
        compiled = original(*args, **kwargs)

        def call(*chunks):
            events.append("call")
            return compiled(*chunks)

        return call

    monkeypatch.setattr(batched, "sharded", counting)
    got = batched.run(core, (a, v), size, fallback=fallback, **options)
    _equal(got, _want(a, v))
    calls, dispatched = 0, []
    for event in events:
        if event == "call":
            calls += 1
        else:
            dispatched.append(calls)
    return dispatched


@pytest.mark.parametrize("in_flight", [0, 1, 2, 5])
def test_at_most_in_flight_calls_are_dispatched_ahead(monkeypatch, in_flight):
    chunks = 7  # 52 rows in chunks of 8
    dispatched = _record(monkeypatch, 52, 8, concurrent=True, devices=jax.devices()[:1],
                         in_flight=in_flight)
    assert dispatched == [min(i + 1 + in_flight, chunks) for i in range(chunks)]


def test_the_default_in_flight_limit(monkeypatch):
    assert batched.IN_FLIGHT == 2
    dispatched = _record(monkeypatch, 52, 8, concurrent=True, devices=jax.devices()[:1])
    assert dispatched == [min(i + 3, 7) for i in range(7)]


def test_a_lapack_core_runs_one_chunk_at_a_time(monkeypatch):
    # concurrent=False (a core with LAPACK calls): each call is read back before the next one
    # starts, whatever in_flight asks, and on one device whatever devices says
    dispatched = _record(monkeypatch, 52, 8, concurrent=False, in_flight=5,
                         devices=jax.devices())
    assert dispatched == list(range(1, 8))


# --------------------------------------------------------------------------- devices


def _check_devices(monkeypatch):
    """Several devices: the results of one device, a sharded core compiled once, one chunk per
    device per call, the in-flight limit counted in calls."""
    d = len(jax.devices())
    a, v = _inputs(45, seed=6)
    one = batched.run(_unsettled_core, (a, v), 8, fallback=_core, concurrent=True,
                      devices=jax.devices()[:1])
    got = batched.run(_unsettled_core, (a, v), 8, fallback=_core, concurrent=True)
    compiled = len(batched._SHARDED)
    _equal(got, _want(a, v))
    _equal(one, got)
    again = batched.run(_unsettled_core, (a, v), 8, fallback=_core, concurrent=True)
    assert len(batched._SHARDED) == compiled  # the sharded core is compiled once
    _equal(again, got)
    calls = -(-6 // d)  # 6 chunks, d per call
    dispatched = _record(monkeypatch, 45, 8, concurrent=True, in_flight=1)
    assert dispatched == [min(i // d + 2, calls) for i in range(6)]  # a call's chunks together
    for total in (1, 13, 37):  # one chunk: no sharding needed; more: the last call filled
        a, v = _inputs(total, seed=total)
        _equal(batched.run(_core, (a, v), 8, concurrent=True), _want(a, v))


@pytest.mark.skipif(len(jax.devices()) < 2, reason="needs several devices")
def test_several_devices_give_the_same_results(monkeypatch):
    _check_devices(monkeypatch)


DEVICES_SCRIPT = textwrap.dedent("""
    import sys
    import jax
    import pytest
    sys.path.insert(0, {tests!r})
    import test_batched
    assert len(jax.devices()) == 3
    with pytest.MonkeyPatch.context() as monkeypatch:
        test_batched._check_devices(monkeypatch)
    print("ok")
""")


@pytest.mark.slow  # a subprocess with three CPU devices: about 10 s on 2 cores
def test_three_cpu_devices_in_a_subprocess():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "")
                        + " --xla_force_host_platform_device_count=3").strip()
    tests = os.path.dirname(os.path.abspath(__file__))
    done = subprocess.run([sys.executable, "-c", DEVICES_SCRIPT.format(tests=tests)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().endswith("ok")
