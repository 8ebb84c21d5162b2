"""Sharding a batch of envs over JAX devices (one CPU device per core, or several hosts).

Uses only JAX's own runtime: a 1-D `Mesh` over `jax.devices()` and a `NamedSharding` that splits
the leading (env) axis. Under `jit`, XLA partitions the vmapped step across the devices. On a CPU,
several devices come from `--xla_force_host_platform_device_count` (set by the entry points, see
experiments/_setup.py); across processes and hosts, `runtime.setup_distributed` (JAX's
multi-controller runtime) makes `jax.devices()` every process's devices: every process then runs
the same program on the same inputs, placed from host copies (`place`), and gathers its results
from all of them (`to_host`). docs/scale-out.md.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def env_sharding(devices=None) -> NamedSharding:
    """Sharding that splits axis 0 (envs) over `devices` (default: all devices)."""
    devices = jax.devices() if devices is None else devices
    return NamedSharding(Mesh(devices, ("envs",)), PartitionSpec("envs"))


def env_devices(num_envs: int, backend: str = "mjx") -> list:
    """The devices a batch of `num_envs` envs is sharded over: the first g of `jax.devices()`, with
    g the greatest common divisor of num_envs and the device count (all of them when they divide
    the batch; one device for `--config paper`'s single env on a 2-device machine).

    With `sim.backend=c` (`backend="c"`) one device: C MuJoCo steps every env of the batch on its
    own thread pool, and a host callback in a program partitioned over several devices runs on the
    first while the others wait for it (at 1024 envs past XLA's 40 s rendezvous limit: the program
    aborted, docs/performance.md)."""
    if backend == "c":
        return jax.devices()[:1]
    return jax.devices()[: _gcd(jax.device_count(), num_envs)]


def check_divisible(num_envs: int, n_devices: int | None = None) -> None:
    """Raise ValueError unless num_envs splits evenly over the devices."""
    n = jax.device_count() if n_devices is None else n_devices
    if num_envs % n:
        raise ValueError(
            f"num_envs={num_envs}: must be a multiple of the device count {n} to shard the batch"
        )


def shard_envs(tree, sharding: NamedSharding | None = None):
    """Place a pytree whose leaves have a leading env axis across the devices (no-op on 1 device)."""
    if jax.device_count() == 1 and sharding is None:
        return tree
    sharding = env_sharding() if sharding is None else sharding
    leaves = jax.tree.leaves(tree)
    if leaves:
        check_divisible(leaves[0].shape[0], sharding.mesh.size)
    return place(tree, sharding)


def place(tree, sharding):
    """`jax.device_put(tree, sharding)` (`sharding`: one for every leaf, or a pytree of them).

    Over several processes each leaf that lives in this process only (a host array, or a result
    of this process's own devices) becomes a global array from its host copy, each process
    keeping the shards of its own devices (`jax.make_array_from_callback`: no collective; every
    process holds the same values, computed by the same program from the same seed); a leaf
    already spread over the processes (a global program's result) is resharded by JAX.
    (`jax.device_put` of a host value there checks that every process holds the same value with
    a collective per leaf: 196 of them for a training state, and a process that arrives 30 s
    after the others fails gloo's connection deadline.)"""
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)
    if isinstance(sharding, jax.sharding.Sharding):
        sharding = jax.tree.map(lambda _: sharding, tree)
    return jax.tree.map(_place_leaf, tree, sharding)


def _place_leaf(x, sharding):
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        return jax.device_put(x, sharding)
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])


def barrier(name: str, timeout_s: float = 900.0) -> None:
    """Wait until every process reaches barrier `name` (at most `timeout_s`); nothing in one
    process. Through the distributed runtime's coordination service, not a device collective:
    processes that reach their first collective far apart (one compiled from the cache, another
    did not) would fail gloo's 30 s connection deadline there."""
    if jax.process_count() == 1:
        return
    from jax._src import distributed  # the runtime's client: jax has no public barrier with a timeout

    distributed.global_state.client.wait_at_barrier(name, int(timeout_s * 1000))


def any_process(flag: bool) -> bool:
    """Whether `flag` is set in any process (a collective: every process must call it at the same
    point); `flag` itself in one process. Lets one process's SIGTERM stop all of them at the same
    chunk instead of leaving the others waiting in the next chunk's collectives."""
    if jax.process_count() == 1:
        return bool(flag)
    from jax.experimental import multihost_utils

    return bool(np.asarray(multihost_utils.process_allgather(np.array([bool(flag)]))).any())


def replicated(tree):
    """The pytree on every device of the env mesh (e.g. a policy's weights)."""
    return place(tree, NamedSharding(env_sharding().mesh, PartitionSpec()))


def to_host(x) -> np.ndarray:
    """A result as a numpy array; over several processes, gathered from every process's devices
    (`multihost_utils.process_allgather`: every process gets the whole array)."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def shard_batch(tree, devices=None):
    """Inside jit: split a minibatch (leading axis) over `devices` (default: all) so that a gradient
    update runs data-parallel (XLA all-reduces the gradients) instead of redundantly on every
    device. No-op on one device or when the batch does not split evenly."""
    devices = jax.devices() if devices is None else devices
    n = len(devices)
    leaves = jax.tree.leaves(tree)
    if n == 1 or not leaves or leaves[0].shape[0] % n:
        return tree
    return jax.lax.with_sharding_constraint(tree, env_sharding(devices))


def padded_size(n: int, blocks: int = 1, n_devices: int | None = None) -> int:
    """The smallest batch >= n per block such that `blocks` equal blocks of it split evenly over
    the devices (`n_devices`, default all): every rollout pads to this (one compiled size, even
    shards)."""
    n_dev = jax.device_count() if n_devices is None else n_devices
    per = n_dev // _gcd(n_dev, blocks)  # a block size that makes blocks * size a multiple of n_dev
    return -(-n // per) * per


def _gcd(a: int, b: int) -> int:
    while b:
        a, b = b, a % b
    return a


def pad_envs(tree, size: int):
    """Pad every leaf's leading (env) axis to `size` by repeating its last row (size >= rows)."""

    def pad(x):
        n = x.shape[0]
        return x if n == size else jax.numpy.concatenate([x, jax.numpy.repeat(x[-1:], size - n, axis=0)])

    return jax.tree.map(pad, tree)
