import pytest

from envs.bench import main


@pytest.mark.parametrize("option", ["--episodes", "--steps", "--resets", "--scene-bank"])
def test_counts_below_one_are_usage_errors(option, capsys):
    with pytest.raises(SystemExit) as info:
        main([option, "0"])
    assert info.value.code == 2 and f"{option} must be >= 1" in capsys.readouterr().err


def test_negative_vector_steps_are_a_usage_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--vector-steps", "-1"])
    assert info.value.code == 2 and "--vector-steps must be >= 0" in capsys.readouterr().err
