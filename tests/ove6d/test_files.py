import numpy as np
import pytest

from ove6d.files import write_atomically


def test_a_failed_write_leaves_the_old_file_and_a_good_one_replaces_it(tmp_path):
    path = tmp_path / "shard.npz"
    write_atomically(path, lambda p: np.savez(p, x=np.arange(3)))
    assert sorted(f.name for f in tmp_path.iterdir()) == ["shard.npz"]  # savez kept the name

    def broken(p):
        open(p, "wb").write(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(path, broken)
    with np.load(path) as data:  # the reader still sees the whole old file
        np.testing.assert_array_equal(data["x"], np.arange(3))
    write_atomically(path, lambda p: np.savez(p, x=np.arange(5)))
    with np.load(path) as data:
        assert len(data["x"]) == 5
