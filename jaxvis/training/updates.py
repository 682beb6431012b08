"""How an agent's season update runs over seeds: one scanned jit, or host-driven epochs.

An :class:`~jaxvis.agents.base.EpochAgent` update is ``prepare``, ``epoch`` over the prepared
inputs' leading axis, then ``finish``. Two loops give the same numbers (tested):
- ``"scan"``: :func:`~jaxvis.agents.base.scan_epochs` (PPO's and IPG's ``update``: a
  ``lax.scan`` of the epochs) in one call per seed path; right
  for accelerators, where one dispatch per update is best;
- ``"host"``: ``prepare``, each epoch with its minibatches unrolled, and ``finish`` as separate
  jitted calls, the epochs looped in Python. XLA:CPU runs CNN update steps inside a while loop
  about 20x slower than unrolled (``benchmarks/scan_vs_loop.py``: 21 s vs 0.9 s for one PPO
  epoch of 8 x 128 on the Kuka net), and unrolling every epoch would make compile time grow
  with ``num_epochs``; so ``"auto"`` picks host on the CPU and scan elsewhere.
- ``"minibatch"``: as ``"host"``, with each epoch itself driven from the host too: the
  minibatch plan, every minibatch step and the epoch's end (IPG's critic step) as separate
  jitted calls. An unrolled epoch of stacked frames is a long program: with 7 frames, Luong-0
  attention and HER, XLA:CPU took minutes and over 7 GB to compile it
  (``benchmarks/memory.py``), where one minibatch step compiles in seconds. So ``"auto"`` on
  the CPU picks ``"minibatch"`` for a torso that stacks frames and ``"host"`` otherwise.
Every loop composes with either seed path of :func:`jaxvis.training.seeds.over_seeds`, and
both honour an agent's early stop (``stop_epochs``, e.g. PPO/IPG's ``target_kl``): the host loop
stops calling epochs once every seed has stopped, and on the vmapped path keeps a stopped
seed's state while the others go on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from jaxvis.agents.base import EPOCH_RAN, EpochAgent, scan_epochs
from jaxvis.training.seeds import loop_seeds, over_seeds, resolve_seed_path
from jaxvis.types import Metrics

UPDATE_LOOPS = ("auto", "scan", "host", "minibatch")


def resolve_update_loop(loop: str, backend: str | None = None, frame_stack: int = 1) -> str:
    """``"scan"``, ``"host"`` or ``"minibatch"``; ``"auto"`` is scan off the CPU and on it
    minibatch for a torso of ``frame_stack > 1`` frames, host otherwise (module docstring)."""
    if loop not in UPDATE_LOOPS:
        raise ValueError(f"update_loop={loop!r} is not allowed; allowed: {UPDATE_LOOPS}")
    if loop != "auto":
        return loop
    if (backend or jax.default_backend()) != "cpu":
        return "scan"
    return "minibatch" if frame_stack > 1 else "host"


@partial(jax.jit, static_argnums=2)
def _slice_at(xs: Any, index: jax.Array, axis: int) -> Any:
    """Slice ``index`` of ``xs`` along ``axis`` (leaves ``[(S,) N, ...]`` -> ``[(S,) ...]``)
    in one dispatch. Made just before its use, so the loop holds one epoch's copy (of IPG's
    replay batch, say), not all ``N``."""
    return jax.tree.map(
        lambda leaf: jax.lax.dynamic_index_in_dim(leaf, index, axis, keepdims=False), xs
    )


@partial(jax.jit, static_argnums=1)
def _mean_minibatches(metrics: list[Metrics], axis: int) -> Metrics:
    """``M`` minibatch metric dicts ``[(S,)]`` -> their means ``[(S,)]``, stacked then
    averaged as ``scan_minibatches`` does."""
    return jax.tree.map(lambda *m: jnp.mean(jnp.stack(m, axis=axis), axis=axis), *metrics)


@partial(jax.jit, static_argnums=1)
def _stack_epochs(metrics: list[Metrics], axis: int) -> Metrics:
    """``N`` metric dicts ``[(S,)]`` -> one dict ``[(S,) N]``."""
    return jax.tree.map(lambda *m: jnp.stack(m, axis=axis), *metrics)


@jax.jit
def keep_stopped(stopped: jax.Array, old: Any, new: Any) -> Any:
    """Per seed (leading axis): the old state where ``stopped`` [S], else the new one."""
    return jax.tree.map(
        lambda o, n: jnp.where(stopped.reshape(-1, *[1] * (n.ndim - 1)), o, n), old, new
    )


@dataclasses.dataclass(frozen=True)
class HostEpochs:
    """The host loop over jitted ``prepare``, unrolled ``epoch`` and ``finish`` calls; the
    epoch axis of the prepared inputs is ``axis`` (1 when the stages are vmapped over seeds,
    0 for one seed). ``stop`` is the jitted ``agent.stop_epochs`` (None: never stops)."""

    prepare: Callable[..., tuple[Any, Any]]
    epoch: Callable[..., tuple[Any, Metrics]]
    finish: Callable[..., tuple[Any, Metrics]]
    axis: int
    stop: Callable[[Metrics], jax.Array] | None = None

    def __call__(self, state: Any, batch: Any, key: jax.Array) -> tuple[Any, Metrics]:
        """Same contract as the scanned update."""
        context, xs = self.prepare(state, batch, key)
        num_epochs = jax.tree.leaves(xs)[0].shape[self.axis]
        metrics, stopped = [], None
        for i in range(num_epochs):
            new_state, epoch_metrics = self.epoch(state, context, _slice_at(xs, i, self.axis))
            if self.stop is None:
                state = new_state
                metrics.append(epoch_metrics)
                continue
            if stopped is None:
                stopped = jnp.zeros(jax.tree.leaves(epoch_metrics)[0].shape, bool)
            state = keep_stopped(stopped, state, new_state) if self.axis else new_state
            metrics.append({**epoch_metrics, EPOCH_RAN: (~stopped).astype(jnp.float32)})
            stopped = stopped | self.stop(epoch_metrics)
            if bool(jnp.all(stopped)):
                break
        return self.finish(state, _stack_epochs(metrics, self.axis))


@dataclasses.dataclass(frozen=True)
class HostMinibatches:
    """One epoch as host-driven jitted calls (loop ``"minibatch"``): the agent's
    ``minibatch_plan``, each ``minibatch`` step on its row of the plan, then ``epoch_end``;
    the same numbers as its ``epoch`` (tested). ``axis`` as :class:`HostEpochs`'."""

    plan: Callable[..., jax.Array]
    minibatch: Callable[..., tuple[Any, Metrics]]
    end: Callable[..., tuple[Any, Metrics]]
    axis: int

    def __call__(self, state: Any, context: Any, x: Any) -> tuple[Any, Metrics]:
        idx = self.plan(context, x)  # [(S,) M, B]
        metrics = []
        for i in range(idx.shape[self.axis]):
            state, step_metrics = self.minibatch(state, context, x, _slice_at(idx, i, self.axis))
            metrics.append(step_metrics)
        state, end_metrics = self.end(state, context, x)
        return state, {**_mean_minibatches(metrics, self.axis), **end_metrics}


def _host_stages(agent: EpochAgent, loop: str, vmap: bool) -> tuple[Callable, ...]:
    """Jitted ``prepare``, ``epoch`` and ``finish`` for the host loop (each vmapped over
    seeds first with ``vmap``); with loop ``"minibatch"`` the epoch is
    :class:`HostMinibatches`."""
    jit = (lambda fn: jax.jit(jax.vmap(fn))) if vmap else jax.jit
    prepare, finish = jit(agent.prepare), jit(agent.finish)
    if loop == "host":
        return prepare, jit(partial(agent.epoch, unroll=True)), finish
    parts = (agent.minibatch_plan, agent.minibatch, agent.epoch_end)
    return prepare, HostMinibatches(*(jit(part) for part in parts), axis=int(vmap)), finish


def make_update(
    agent: EpochAgent, seed_path: str = "auto", loop: str = "auto"
) -> Callable[[Any, Any, jax.Array], tuple[Any, Metrics]]:
    """``update(states [S], batches [S], keys [S]) -> (states [S], metrics [S])``.

    On the sequential seed path the host loop runs each seed's whole update in turn, so the
    states are sliced and restacked once per update, not once per epoch.

    Args:
        agent: the agent; its stages must be pure per seed.
        seed_path: ``over_seeds`` path (``"auto"``, ``"vmap"``, ``"sequential"``).
        loop: ``"auto"``, ``"scan"``, ``"host"`` or ``"minibatch"`` (module docstring).
    """
    loop = resolve_update_loop(loop, frame_stack=agent.config.network.frame_stack)
    if loop == "scan":
        return over_seeds(partial(scan_epochs, agent), seed_path)
    stop = agent.stop_epochs if agent.stops_early else None
    if resolve_seed_path(seed_path) == "vmap":
        stop = stop and jax.jit(jax.vmap(stop))
        return HostEpochs(*_host_stages(agent, loop, vmap=True), axis=1, stop=stop)
    stages = _host_stages(agent, loop, vmap=False)
    return loop_seeds(HostEpochs(*stages, axis=0, stop=stop and jax.jit(stop)))
