"""Every script in examples/ runs as a user would run it, and says what it promised."""

import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run_example(name: str, *args: str) -> str:
    done = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_every_example_has_a_test():
    tested = set(re.findall(r'run_example\("(\w+\.py)"', Path(__file__).read_text()))
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_estimate_from_files_finds_the_pose(tmp_path):
    out = run_example("estimate_from_files.py", "--out-dir", str(tmp_path))
    assert '"status": "ok"' in out
    assert "(correct at 0.1 d)" in out
    for name in ("depth.png", "mask.png", "K.json"):
        assert (tmp_path / name).is_file()


def test_wrapper_loop_plays_its_episodes(tmp_path):
    out = run_example("wrapper_loop.py", "--episodes", "2", "--db-dir", str(tmp_path))
    assert len(re.findall(r"^episode \d: pose ok", out, flags=re.M)) >= 1
    assert re.search(r"^\d of 2 picked on estimated poses$", out, flags=re.M)


def test_train_sb3_estimated_writes_a_policy(tmp_path):
    out = run_example("train_sb3_estimated.py", "--steps", "300", "--out-dir", str(tmp_path))
    assert "300 steps in" in out
    assert (tmp_path / "policy.zip").stat().st_size > 10_000


def test_onboard_and_bench_scores_the_meshes(tmp_path):
    out = run_example("onboard_and_bench.py", "--out-dir", str(tmp_path), "--scenes", "1")
    assert "| ove6d+icp |" in out
    assert (tmp_path / "bench" / "targets.csv").is_file()


def test_bop_roundtrip_scores_what_it_wrote(tmp_path):
    out = run_example("bop_roundtrip.py", "--out-dir", str(tmp_path), "--scenes", "1")
    match = re.search(r"(\d+) estimates in .*-test\.csv; ADD\(-S\) recall ([\d.]+) %", out)
    assert match and int(match.group(1)) >= 3
    assert float(match.group(2)) >= 50.0
    assert (tmp_path / "simclutter" / "test_targets_bop19.json").is_file()
