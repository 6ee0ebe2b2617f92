"""Embarrassingly parallel work: in this process, or as Ray tasks (a local cluster of
``ray_workers`` processes, or an existing cluster at ``ray_address``).

Ray is optional (``pip install 'ove6d-sim[ray]'``); without it everything runs here. A work
function must be a module-level function of one picklable item whose result depends on that
item only (its seeds included): then the results are the same wherever it runs, and
:func:`parallel_map` returns them in the order of the items.

Convention: a local cluster is started for one :func:`parallel_map` and shut down after it;
tasks ask for one CPU each (Ray then sets ``OMP_NUM_THREADS=1`` in them).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TypeVar

from tqdm import tqdm

from ove6d.config import check_fields

T = TypeVar("T")
R = TypeVar("R")
PARTS_PER_WORKER = 2
LOCAL_OBJECT_STORE_BYTES = 256 * 2**20
"""Object store of a local cluster: results are small (rows, a few images)."""


@dataclass(frozen=True)
class ParallelConfig:
    ray_workers: int = field(default=0, metadata={
        "help": "run on a local Ray cluster of this many processes (0: no Ray, in this "
                "process)"})
    ray_address: str = field(default="", metadata={
        "help": "run on this existing Ray cluster (e.g. auto, ray://head:10001)"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.ray_workers < 0:
            raise ValueError(f"ray_workers must be >= 0, got {self.ray_workers}")

    @property
    def uses_ray(self) -> bool:
        return bool(self.ray_workers or self.ray_address)


def parallel_map(fn: Callable[[T], R], items: Sequence[T], config: ParallelConfig,
                 desc: str = "work", unit: str = "item") -> list[R]:
    """``[fn(item) for item in items]``, here or as Ray tasks, with a progress bar.

    Raises:
        ImportError: Ray was asked for and is not installed (the message says how to get it).
        Whatever ``fn`` raised, for the first failed item.
    """
    items = list(items)
    if not config.uses_ray:
        return [fn(item) for item in tqdm(items, desc=desc, unit=unit, disable=len(items) < 2)]
    with ray_session(config) as ray:
        task = ray.remote(num_cpus=1)(fn)
        pending = [task.remote(item) for item in items]
        order = {ref: i for i, ref in enumerate(pending)}
        results: list = [None] * len(items)
        with tqdm(total=len(items), desc=f"{desc} (Ray)", unit=unit) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                results[order[done[0]]] = ray.get(done[0])
                bar.update(1)
        return results


def parallelism(config: ParallelConfig) -> int:
    """How many items run at once: 1 here, the CPUs of the cluster with Ray."""
    if not config.uses_ray:
        return 1
    if config.ray_workers and not config.ray_address:
        return config.ray_workers
    with ray_session(config) as ray:
        return max(1, int(ray.cluster_resources().get("CPU", 1)))


def work_parts(count: int, config: ParallelConfig) -> list[range]:
    """``range(count)`` cut for :func:`parallel_map`: whole here; with Ray,
    :data:`PARTS_PER_WORKER` parts per worker (each part pays its own set-up, an environment or
    an estimator, so parts are few; more than one per worker evens out uneven ones)."""
    return chunks(count, 1 if not config.uses_ray else PARTS_PER_WORKER * parallelism(config))


def chunks(count: int, parts: int) -> list[range]:
    """``range(count)`` cut into at most ``parts`` contiguous, nearly equal, non-empty pieces."""
    if count < 0 or parts < 1:
        raise ValueError(f"chunks of {count} items in {parts} parts")
    parts = min(parts, count)
    bounds = [count * k // parts for k in range(parts + 1)] if parts else [0]
    return [range(a, b) for a, b in zip(bounds, bounds[1:])]


@contextmanager
def ray_session(config: ParallelConfig) -> Iterator:
    """The ``ray`` module, connected: to the cluster already joined by this process, to
    ``config.ray_address``, or to a local cluster of ``config.ray_workers`` processes started
    for the block (and shut down after it); the workers import the project as this process
    does.

    Raises:
        ImportError: Ray is not installed (the message says how to get it).
    """
    ray = _import_ray()
    if ray.is_initialized():
        yield ray
        return
    if config.ray_address:
        ray.init(address=config.ray_address, logging_level="WARNING", log_to_driver=False)
    else:
        ray.init(num_cpus=max(config.ray_workers, 1), include_dashboard=False,
                 object_store_memory=LOCAL_OBJECT_STORE_BYTES, logging_level="WARNING",
                 log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(_import_roots())}})
    try:
        yield ray
    finally:
        ray.shutdown()


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ImportError("--ray-workers / --ray-address need Ray: pip install "
                          "'ove6d-sim[ray]' (or pip install ray)") from None
    return ray


def _import_roots() -> list[str]:
    """Folders this process imports the project from (for the workers to do the same)."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    extra = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return [here, *extra]
