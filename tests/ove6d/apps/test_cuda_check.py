import pytest
import torch

from ove6d.apps.cuda_check import (
    check_bench,
    check_codebook,
    check_training,
    format_table,
    main,
    verdict,
)
from ove6d.training.triplets import TripletConfig


def test_the_gpu_check_runs_its_three_checks_and_the_cpu_agrees_with_itself(tmp_path):
    """The script a GPU machine runs, here with the CPU as the device under check (tiny
    sizes): the same codebook twice, the same bench twice, two training steps."""
    results = {"codebook": check_codebook("cpu", views=40),
               "bench": check_bench("cpu", scenes=1, views=60, out_dir=tmp_path, per_family=1),
               "training": check_training("cpu", 2, tmp_path,
                                          TripletConfig(objects_per_batch=2, views_per_object=4),
                                          preset="tiny")}
    assert results["codebook"]["min_cosine"] == pytest.approx(1.0, abs=1e-6)
    assert results["bench"]["targets"] >= 3
    assert results["training"]["steps"] == 2 and results["training"]["images_per_s"] > 0
    assert verdict(results, "cpu", 0.999, 2.0) == []
    assert "| bench ove6d+icp: ADD(-S) % |" in format_table(results, "cpu")
    results["codebook"]["min_cosine"] = 0.5
    assert verdict(results, "cpu", 0.999, 2.0)[0].startswith("codebook embeddings differ")


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_the_gpu_check_exits_2_where_torch_sees_no_gpu(capsys):
    assert main(["--device", "cuda"]) == 2
    assert "sees no GPU" in capsys.readouterr().err
