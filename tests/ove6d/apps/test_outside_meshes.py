from ove6d.apps.outside_meshes import main
from ove6d.mesh import MESH_SUFFIXES, load_mesh


def test_the_folder_holds_nine_loadable_meshes_in_millimetres(tmp_path):
    assert main(["--out-dir", str(tmp_path)]) == 0
    files = sorted(p for p in tmp_path.iterdir() if p.suffix in MESH_SUFFIXES)
    assert len(files) == 9
    for path in files:
        extents = load_mesh(path, units="mm").extents
        assert 0.02 < extents.max() < 0.2  # 2-20 cm: the files are in millimetres
    assert not load_mesh(tmp_path / "tube.stl", units="mm").is_watertight
