import pytest

from ove6d.apps.score_threshold import lowest_threshold, main, sweep


def _row(score, add_d):
    return {"method": "m", "score": str(score), "add_d": "" if add_d is None else str(add_d)}


ROWS = [_row(0.9, 0.05), _row(0.8, 0.02), _row(0.7, 0.3), _row(0.6, 0.05), _row(0.0, None)]


def test_sweep_on_a_hand_computed_case():
    table = {r["threshold"]: r for r in sweep(ROWS, thresholds=(0.0, 0.65, 0.75, 0.95))}
    # 0.0: the four poses are ok (no pose never is); 3 of them right.
    assert table[0.0]["ok_share"] == pytest.approx(0.8)
    assert table[0.0]["precision"] == pytest.approx(0.75) and table[0.0]["recall"] == 1.0
    # 0.65: 0.9, 0.8, 0.7 ok; 2 of 3 right; 2 of the 3 right answers ok.
    assert table[0.65]["precision"] == pytest.approx(2 / 3)
    assert table[0.65]["recall"] == pytest.approx(2 / 3)
    assert table[0.75]["precision"] == 1.0 and table[0.75]["ok_share"] == pytest.approx(0.4)
    assert table[0.95]["ok_share"] == 0.0
    assert lowest_threshold(sweep(ROWS, (0.0, 0.65, 0.75, 0.95)), 0.95) == 0.75


def test_a_missing_run_is_a_clear_error(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert "targets.csv not found" in capsys.readouterr().err
