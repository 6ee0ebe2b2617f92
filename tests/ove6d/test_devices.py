import numpy as np
import pytest
import torch

from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.devices import module_device, resolve_device, to_numpy
from ove6d.network import PRESETS, OVE6DNet, encode
from ove6d.parallel import ParallelConfig
from ove6d.training.trainer import TrainConfig


def test_auto_is_the_gpu_when_torch_sees_one_else_the_cpu():
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == torch.device("cpu")


def test_unknown_names_and_a_missing_gpu_raise_naming_the_problem():
    with pytest.raises(ValueError, match="one of .*'auto', 'cpu', 'cuda'.*got 'gpu'"):
        resolve_device("gpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="sees no GPU"):
            resolve_device("cuda")


def test_the_network_runs_where_its_parameters_are_and_answers_in_numpy():
    network = OVE6DNet(PRESETS["tiny"]).eval()
    assert module_device(network) == torch.device("cpu")
    assert module_device(torch.nn.ReLU()) == torch.device("cpu")  # no parameters
    crops = np.random.default_rng(0).random((3, 32, 32), dtype=np.float32)
    embeddings, features = encode(network, crops, keep_features=True)
    assert isinstance(embeddings, np.ndarray) and embeddings.shape == (3, 64)
    np.testing.assert_allclose(np.linalg.norm(embeddings, axis=1), 1.0, atol=1e-5)
    assert features.shape[0] == 3
    tensor = torch.ones(2, requires_grad=True)
    assert to_numpy(tensor * 2).tolist() == [2.0, 2.0]


def test_training_and_the_bench_refuse_devices_they_cannot_use():
    with pytest.raises(ValueError, match="device"):
        TrainConfig(device="gpu")
    with pytest.raises(ValueError, match="Ray tasks"):
        BenchConfig(device="cuda", parallel=ParallelConfig(ray_workers=2))
