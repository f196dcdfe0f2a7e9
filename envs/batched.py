"""The executor of the panel methods: a compiled function of a chunk of inputs, run over a batch
of any size, chunk by chunk, on every local device.

:mod:`panel2d` and :mod:`panel3d` compile one *core* per problem size: a jitted function of a
chunk of ``C`` inputs (airfoils, wing configurations) along the leading axis of its arrays that
returns its outputs (a pytree of arrays with the same leading axis) and a boolean ``(C,)`` mask
of the rows it settled (an iterative solve that may not converge). :func:`run` calls it over a
batch of any size:

* **Chunks**: the batch is cut into chunks of ``size`` rows, the last padded with copies of its
  first row (a real input: zeros would make a singular matrix), so that one compiled program
  serves every chunk and the memory is bounded by the chunk whatever the batch size.
  :func:`chunk_size` picks ``size``: the requested chunk, or for a smaller batch the next power
  of two of its size (at least :data:`MIN_CHUNK`), which bounds the number of compilations.
* **Host slicing**: concrete inputs are sliced and the results reassembled on the host (NumPy):
  a device slice per chunk would compile one program per offset. Traced inputs (a call under
  ``jax.jit``) go through one ``lax.map`` over the stacked chunks, which runs them one after
  the other.
* **Devices**: a core whose program has no LAPACK custom call (``concurrent``) runs one chunk
  per device per call, ``jax.shard_map`` over a mesh of the devices (default: every local
  device of the default backend), each device running the one-device program on its chunk;
  the last call is filled with copies of its last chunk. The chunks, their padding and the
  results do not depend on the device count. On a CPU, one device per core needs
  ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` before JAX starts (a single CPU device
  runs a program on one core, XLA spreading only its largest loops over the others).
* **In flight**: up to :data:`IN_FLIGHT` calls of a concurrent core are dispatched ahead of the
  one being read back, so that the host's slicing and reading overlaps the devices' work.
* **LAPACK**: a core with LAPACK calls (``concurrent=False``: ``jnp.linalg.solve``) stays on
  the default device and runs one chunk at a time, each read back before the next starts.
  jaxlib's batched CPU factorisation hands parts of its batch to XLA's intra-op thread pool and
  waits for them; two at once can hold every thread of the pool (two on a 2-core machine) and
  wait for each other forever (seen: two ``sgetrf`` calls, each blocked in
  ``ParallelBatchMap``), and XLA's CPU runtime runs independent work at once (programs
  dispatched to several CPU devices, independent custom calls within one program).
* **Fallback**: rows the core did not settle (``False`` in its mask) are computed again by
  ``fallback`` (a direct solve), their rows padded to the next power of two (at least
  :data:`MIN_CHUNK`, :func:`pad_rows`); the fallback's results are read back before the next
  call is read. Traced calls cannot hand rows on (the mask is not known on the host): they
  return the core's results as they are.
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

__all__ = [
    "IN_FLIGHT",
    "MIN_CHUNK",
    "check_chunk",
    "chunk_size",
    "concrete",
    "float_dtype",
    "is_traced",
    "pad_rows",
    "run",
    "sharded",
]

#: The smallest chunk (and fallback batch) a small batch is padded to.
MIN_CHUNK = 8
#: Calls of a concurrent core dispatched ahead of the one read back: a few keep the devices busy
#: while the host slices and reads; all of a large grid at once made :mod:`panel2d`'s table
#: about a quarter slower (every call's buffers live at once, and XLA's CPU runtime interleaves
#: the programs) and would hold every chunk's memory at once, not the few that the panel
#: methods' ``memory_bytes`` estimates count.
IN_FLIGHT = 2

_SHARDED: dict = {}


class _Chunk(NamedTuple):
    count: int  # the real rows; the rest of the chunk is padding
    inputs: tuple  # the chunk's arrays, ``size`` rows each


def check_chunk(chunk: Any) -> None:
    """Raise ``ValueError`` (``chunk: ...``) unless ``chunk`` is a positive integer."""
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 1:
        raise ValueError(f"chunk: expected a positive integer, got {chunk!r}")


def chunk_size(chunk: int, total: int, traced: bool = False) -> int:
    """Rows per compiled call for a batch of ``total``: ``chunk``, or for a smaller batch the
    next power of two of ``total`` (at least :data:`MIN_CHUNK`, at most ``chunk``), which
    bounds the number of compilations. ``traced`` (a call under ``jax.jit``, ``jax.grad`` or
    ``jax.vmap``, traced once into its caller's program): a smaller batch is one chunk of its
    own size, unpadded (padding would only add work to every gradient and every ``vmap``
    lane)."""
    check_chunk(chunk)
    if total >= chunk:
        return int(chunk)
    if traced:
        return max(int(total), 1)
    return max(min(MIN_CHUNK, int(chunk)), 1 << max(total - 1, 0).bit_length())


def is_traced(*values: Any) -> bool:
    """Whether any leaf of ``values`` is a JAX tracer (a call under ``jax.jit``, ``jax.grad``,
    ``jax.vmap``, ...), whose values are not known on the host."""
    return any(isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(values))


def concrete(value: Any, placeholder: float) -> Any:
    """``value`` for a host-side check, or, where it is a tracer (its values unknown on the
    host), an array of its shape filled with ``placeholder``, a value the check accepts: the
    concrete inputs of a traced call are still checked, and the shapes of all of them."""
    if isinstance(value, jax.core.Tracer):
        return np.full(np.shape(value), placeholder)
    return value


def float_dtype(*values: Any) -> np.dtype:
    """The floating dtype the panel methods compute in for ``values``: JAX's type promotion
    of the values (Python numbers are weakly typed: they take the default float, float64 under
    ``jax_enable_x64``, unless an array of another float dtype is among them; integers become
    the default float), at least float32."""
    dtype = jnp.result_type(*values)
    if not jnp.issubdtype(dtype, jnp.inexact):
        dtype = jnp.result_type(float)
    return jnp.promote_types(jnp.float32, dtype)


def pad_rows(v: np.ndarray) -> np.ndarray:
    """``v`` with its leading axis padded to the next power of two (at least
    :data:`MIN_CHUNK`) by copies of row 0: the bucketed shapes of the fallback's calls."""
    target = max(MIN_CHUNK, 1 << max(v.shape[0] - 1, 0).bit_length())
    return np.concatenate([v, np.repeat(v[:1], target - v.shape[0], axis=0)])


def sharded(core: Callable, devices: Sequence, n_args: int = 1) -> Callable:
    """``core`` (of ``n_args`` chunk arrays) under ``jax.shard_map`` over a mesh of
    ``devices``, each device running ``core``'s program on its slice of the leading axis;
    compiled once per core and device set (a ``partial`` is keyed by its function and
    keywords, so that a fresh ``partial`` of the same core finds the compiled one)."""
    devices = tuple(devices)
    if isinstance(core, partial) and not core.args:
        key = (core.func, tuple(sorted(core.keywords.items())), devices, n_args)
    else:
        key = (core, devices, n_args)
    compiled = _SHARDED.get(key)
    if compiled is None:
        mesh = Mesh(np.array(devices), ("chunks",))
        specs = P("chunks") if n_args == 1 else (P("chunks"),) * n_args
        compiled = _SHARDED[key] = jax.jit(jax.shard_map(
            core, mesh=mesh, in_specs=specs, out_specs=P("chunks"), check_vma=False))
    return compiled


def run(core: Callable, inputs: Sequence, size: int, *, fallback: Callable | None = None,
        concurrent: bool = False, devices: Sequence | None = None,
        order: np.ndarray | None = None, in_flight: int = IN_FLIGHT) -> Any:
    """``core`` over the leading axis of ``inputs``, ``size`` rows per call (module docstring).

    Parameters
    ----------
    core : callable
        ``core(*chunk) -> (outputs, settled)`` for a chunk of ``size`` rows of each of
        ``inputs``: a pytree of arrays with ``size`` rows, and a boolean ``(size,)`` mask.
    inputs : sequence of arrays
        The batch, every array with the same leading axis (of any length, 0 included).
    size : int
        Rows per call (:func:`chunk_size`).
    fallback : callable, optional
        ``fallback(*rows) -> (outputs, _)`` recomputes the rows ``core`` did not settle (their
        inputs padded by :func:`pad_rows`); ``None``: the mask is not looked at.
    concurrent : bool
        Whether ``core``'s program can run on several devices at once (no LAPACK custom call):
        then its chunks are split over ``devices`` and up to ``in_flight`` calls are dispatched
        ahead; otherwise one chunk at a time on the default device.
    devices : sequence of devices, optional
        Where a concurrent core runs (default: ``jax.local_devices()``); fewer than two: one
        chunk per call on the default device. The results do not depend on them.
    order : array of int, optional
        A permutation of the rows to run them in (similar inputs next to each other); undone on
        the results.
    in_flight : int
        Calls of a concurrent core dispatched ahead of the one read back (:data:`IN_FLIGHT`).

    Returns
    -------
    The outputs of ``core`` for every row, in the order of ``inputs``: NumPy arrays for concrete
    inputs, JAX arrays for traced ones. An empty batch gives empty arrays of the shapes and
    dtypes ``core`` would return (``jax.eval_shape``, nothing is run).
    """
    inputs = tuple(inputs)
    total = inputs[0].shape[0]
    host = not any(isinstance(v, jax.core.Tracer) for v in inputs)
    if host:  # slice on the host: a device slice per chunk would compile one program per offset
        inputs = tuple(np.asarray(v) for v in inputs)
    xp = np if host else jnp
    if order is not None:
        inputs = tuple(v[order] for v in inputs)
    if total == 0:
        shapes, _ = jax.eval_shape(core, *(jax.ShapeDtypeStruct((size,) + v.shape[1:], v.dtype)
                                           for v in inputs))
        return jax.tree_util.tree_map(lambda s: xp.zeros((0,) + s.shape[1:], s.dtype), shapes)
    chunks = []
    for start in range(0, total, size):
        stop = min(start + size, total)
        part = [v[start:stop] for v in inputs]
        pad = size - (stop - start)
        if pad:  # copies of a real row: zeros would make a singular matrix
            part = [xp.concatenate([v, xp.repeat(v[:1], pad, axis=0)]) for v in part]
        chunks.append(_Chunk(stop - start, tuple(part)))

    pieces = []

    def collect(some, out, settled):  # read a call's results back, in order
        if host:
            out, settled = jax.tree_util.tree_map(np.asarray, out), np.asarray(settled)
        for i, chunk in enumerate(some):
            rows = slice(i * size, i * size + chunk.count)
            piece = jax.tree_util.tree_map(lambda v, r=rows: v[r], out)
            failed = (np.flatnonzero(~settled[rows]) if host and fallback is not None
                      else np.zeros(0, int))
            if failed.size:  # rows the core did not settle: the fallback, read back at once
                again, _ = fallback(*(pad_rows(v[failed]) for v in chunk.inputs))
                piece = jax.tree_util.tree_map(
                    lambda v, w, f=failed: _set_rows(v, f, np.asarray(w)[:f.size]), piece,
                    again)
            pieces.append(piece)

    pending = collections.deque()  # calls dispatched and not yet read back
    ahead = in_flight if concurrent else 0  # LAPACK: each call read back before the next

    def launch(some, result):
        pending.append((some, *result))
        if len(pending) > ahead:
            collect(*pending.popleft())

    split = None
    if host and concurrent and len(chunks) > 1:
        devices = tuple(jax.local_devices() if devices is None else devices)
        if len(devices) > 1:
            split = sharded(core, devices, len(inputs))
    if split is not None:
        d = len(devices)
        for first in range(0, len(chunks), d):
            some = chunks[first:first + d]
            filled = some + [some[-1]] * (d - len(some))
            launch(some, split(*(np.concatenate([c.inputs[k] for c in filled])
                                 for k in range(len(inputs)))))
    elif host:
        for chunk in chunks:
            launch([chunk], core(*chunk.inputs))
    else:  # traced: one program for every chunk, lax.map runs them one after the other
        outs, settled = jax.lax.map(
            lambda part: core(*part),
            tuple(jnp.stack([c.inputs[k] for c in chunks]) for k in range(len(inputs))))
        for i, chunk in enumerate(chunks):
            launch([chunk], (jax.tree_util.tree_map(lambda v, i=i: v[i], outs), settled[i]))
    while pending:
        collect(*pending.popleft())
    if len(pieces) == 1:
        joined = pieces[0]
    else:
        joined = jax.tree_util.tree_map(lambda *vs: xp.concatenate(vs), *pieces)
    if order is not None:
        undo = np.argsort(order)
        joined = jax.tree_util.tree_map(lambda v: v[undo], joined)
    return joined


def _set_rows(v: np.ndarray, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A copy of ``v`` with ``v[rows] = values``."""
    v = v.copy()
    v[rows] = values
    return v
