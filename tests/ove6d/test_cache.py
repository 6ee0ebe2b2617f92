from pathlib import Path

from ove6d.cache import DEFAULT_VIEWS, default_codebook_dir, resolve_codebook_dir


def test_codebooks_of_another_size_live_beside_the_default_ones(monkeypatch, tmp_path):
    monkeypatch.setenv("OVE6D_CACHE", str(tmp_path))
    assert Path(default_codebook_dir()) == tmp_path / "codebooks"
    assert default_codebook_dir(DEFAULT_VIEWS) == default_codebook_dir()
    assert Path(default_codebook_dir(500)) == tmp_path / "codebooks-n500"
    assert resolve_codebook_dir("", 500) == default_codebook_dir(500)
    assert resolve_codebook_dir("my-db", 500) == "my-db"  # a given database is used as is
