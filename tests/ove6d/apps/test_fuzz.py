import time

from ove6d.apps import fuzz
from ove6d.apps.fuzz import FuzzConfig, run_fuzz


def test_a_seeded_subset_of_malformed_inputs_gives_only_answers_and_clear_errors():
    summary = run_fuzz(FuzzConfig(cases=420, seed=7), progress=False)
    assert summary["failures"] == []
    assert summary["totals"]["clear"] > 200  # most broken files are refused, by a message
    assert all(sum(counts.values()) == 30 for counts in summary["outcomes"].values())
    # Onboarding ran CoACD workers (the seed and the meshes that still load), memory counted.
    assert sum(summary["coacd_workers"].values()) > 1
    assert 10 < summary["coacd_worker_peak_mb"] < 2048
    assert "CoACD workers:" in fuzz.format_summary(summary)


def test_the_harness_reports_tracebacks_and_hangs(monkeypatch):
    good = dict(fuzz.READERS)

    def crashes_on_cases(path):  # the seed file reads; its broken copies crash
        if "seed" not in path.parts:
            raise KeyError("inner")
        return good["K.json"](path)

    def hangs_on_cases(path):
        if "seed" not in path.parts:
            time.sleep(5)
        return good["mask.png"](path)

    monkeypatch.setitem(fuzz.READERS, "K.json", crashes_on_cases)
    monkeypatch.setitem(fuzz.READERS, "mask.png", hangs_on_cases)
    summary = run_fuzz(FuzzConfig(cases=22, seed=0, case_timeout_s=1), progress=False)
    outcomes = {f["reader"]: f["outcome"] for f in summary["failures"]}
    assert outcomes == {"K.json": "traceback", "mask.png": "timeout"}
    assert "KeyError" in next(f["detail"] for f in summary["failures"] if f["reader"] == "K.json")
