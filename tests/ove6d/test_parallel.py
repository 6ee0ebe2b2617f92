import sys

import numpy as np
import pytest

from ove6d.parallel import ParallelConfig, chunks, parallel_map, parallelism, work_parts


def _draws(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random(3)


def _fails_on_two(item: int) -> int:
    if item == 2:
        raise ValueError(f"item {item} is bad")
    return item


def test_chunks_cut_a_range_into_contiguous_nearly_equal_pieces():
    assert chunks(10, 3) == [range(0, 3), range(3, 6), range(6, 10)]
    assert chunks(2, 5) == [range(0, 1), range(1, 2)]
    assert chunks(4, 1) == [range(0, 4)]
    assert chunks(0, 4) == []
    with pytest.raises(ValueError):
        chunks(3, 0)


def test_without_ray_the_work_runs_here_in_order():
    config = ParallelConfig()
    assert not config.uses_ray and parallelism(config) == 1
    out = parallel_map(_draws, [3, 1, 2], config)
    for seed, draws in zip([3, 1, 2], out):
        np.testing.assert_array_equal(draws, _draws(seed))
    with pytest.raises(ValueError, match="ray_workers must be >= 0"):
        ParallelConfig(ray_workers=-1)


def test_asking_for_ray_without_it_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'ove6d-sim\[ray\]'"):
        parallel_map(_draws, [1], ParallelConfig(ray_workers=2))


def test_ray_tasks_return_the_serial_results_in_order(ray_workers):
    items = list(range(7))
    serial = parallel_map(_draws, items, ParallelConfig())
    remote = parallel_map(_draws, items, ray_workers)
    assert len(remote) == 7
    for a, b in zip(serial, remote):
        np.testing.assert_array_equal(a, b)
    assert parallelism(ray_workers) == 2


def test_an_error_in_a_ray_task_surfaces_as_itself(ray_workers):
    with pytest.raises(ValueError, match="item 2 is bad"):
        parallel_map(_fails_on_two, [0, 1, 2, 3], ray_workers)


def test_work_is_one_part_here_and_two_parts_a_worker_on_ray(ray_workers):
    assert work_parts(9, ParallelConfig()) == [range(0, 9)]
    parts = work_parts(9, ray_workers)
    assert len(parts) == 4 and [i for p in parts for i in p] == list(range(9))
