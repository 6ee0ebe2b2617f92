import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh

from ove6d.mesh import export_mesh
from ove6d.objects import collision
from ove6d.objects.collision import DecompositionConfig
from ove6d.objects.library import load_user_object


def _l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=[0.12, 0.02, 0.04])
    a.apply_translation([0.06, 0.01, 0.02])
    b = trimesh.creation.box(extents=[0.02, 0.08, 0.04])
    b.apply_translation([0.01, 0.04, 0.02])
    return trimesh.boolean.union([a, b], engine="manifold")


def test_coacd_splits_an_l_shape_and_caches_by_hash(tmp_path, monkeypatch):
    mesh = _l_shape()
    parts = collision.convex_decomposition(mesh, cache_dir=tmp_path)
    assert len(parts) >= 2
    assert sum(p.volume for p in parts) < 1.1 * mesh.volume  # not just one hull of the L
    assert sum(p.volume for p in parts) > 0.9 * mesh.volume
    assert len(list(tmp_path.glob("*.npz"))) == 1

    def refuse(*args, **kwargs):
        raise AssertionError("cache miss: CoACD ran again")

    monkeypatch.setattr(collision, "_decompose", refuse)
    cached = collision.convex_decomposition(mesh, cache_dir=tmp_path)
    assert len(cached) == len(parts)
    for p, q in zip(parts, cached):
        np.testing.assert_array_equal(p.vertices, q.vertices)
    # Another mesh (or other parameters) is another cache entry.
    with pytest.raises(AssertionError, match="cache miss"):
        collision.convex_decomposition(mesh, DecompositionConfig(threshold=0.1),
                                      cache_dir=tmp_path)


def test_user_object_from_file(tmp_path):
    path = export_mesh(_l_shape(), tmp_path / "bracket.ply", units="mm")
    obj = load_user_object(path, units="mm", density_kg_m3=2700.0, cache_dir=tmp_path / "cache")
    assert obj.family == "user" and obj.name == "bracket"
    assert len(obj.collision_parts) >= 2
    assert obj.mass_kg == pytest.approx(2700.0 * obj.mesh.volume)
    np.testing.assert_allclose(np.asarray(obj.mesh.bounds).mean(axis=0), 0.0, atol=1e-9)


def test_an_open_mesh_decomposes_in_bounded_time(tmp_path):
    from ove6d.objects.library import make_object

    can = make_object("can", 3).mesh
    top = can.triangles_center[:, 2] > can.bounds[1, 2] - 1e-4
    open_can = trimesh.Trimesh(can.vertices, can.faces[~top])  # not watertight
    assert not open_can.is_watertight
    parts = collision.convex_decomposition(open_can, DecompositionConfig(time_limit_s=60),
                                          cache_dir=tmp_path)
    assert len(parts) >= 1 and all(p.is_convex for p in parts)
    inside = trimesh.sample.volume_mesh(can, 300)  # the pieces fill the closed can
    covered = np.any([p.contains(inside) for p in parts], axis=0)
    assert covered.mean() > 0.9


def _box_and_ball() -> trimesh.Trimesh:
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.01)
    ball.apply_translation([0.1, 0.0, 0.0])
    return trimesh.util.concatenate([trimesh.creation.box((0.02, 0.02, 0.02)), ball])


def test_past_the_time_limit_the_hulls_of_the_connected_parts_stand_in(tmp_path, caplog):
    config = DecompositionConfig(time_limit_s=0.01)
    parts = collision.convex_decomposition(_box_and_ball(), config, cache_dir=tmp_path)
    assert len(parts) == 2
    assert "CoACD timed out after 0.01 s on a 92-face mesh: using the convex hulls of its 2 " \
           "connected part(s)" in caplog.text
    assert len(list(tmp_path.glob("*.npz"))) == 1  # cached: no second wait...
    longer = collision.convex_decomposition(_box_and_ball(), DecompositionConfig(time_limit_s=60),
                                            cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 2  # ...unless given more time
    assert all(p.is_convex for p in longer)


def _address_space_mb(code: str) -> float:
    """VmSize of a fresh interpreter after running ``code``, MiB."""
    probe = code + "\nprint(next(l for l in open('/proc/self/status') if l.startswith('VmSize')))"
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True, text=True)
    return int(out.stdout.split()[1]) / 1024


def test_a_worker_past_its_memory_ceiling_is_a_fallback_that_says_so(tmp_path, caplog):
    # Just above what the worker needs to start: CoACD's first large allocation fails.
    ceiling = int(_address_space_mb("import numpy, coacd")) + 16
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    mesh.vertices += np.random.default_rng(0).normal(0, 5e-4, mesh.vertices.shape)
    config = DecompositionConfig(memory_limit_mb=ceiling, time_limit_s=60)
    parts = collision.convex_decomposition(mesh, config, cache_dir=tmp_path)
    assert len(parts) == 1 and parts[0].is_convex  # the hull of the one connected part
    assert (f"CoACD exceeded its memory ceiling of {ceiling} MB on a 5120-face mesh"
            in caplog.text)


@pytest.mark.parametrize(("worker", "said"), [
    ("import os; os.abort()", "crashed (signal SIGABRT: no output)"),
    ("print('libfoo: cannot go on'); raise SystemExit(5)",
     "crashed (exit code 5: libfoo: cannot go on)"),
    ("from ove6d.objects import coacd_worker as w\n"
     "def fail(folder): raise ValueError('no manifold here')\n"
     "w.decompose = fail\nraise SystemExit(w.main())",
     "raised ValueError: no manifold here"),
])
def test_the_fallback_says_how_the_worker_failed(tmp_path, monkeypatch, caplog, worker, said):
    (tmp_path / "failing_worker.py").write_text(worker + "\n")
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    monkeypatch.setattr(collision, "WORKER_MODULE", "failing_worker")
    parts = collision.convex_decomposition(_box_and_ball(), cache_dir=tmp_path / "cache")
    assert len(parts) == 2
    assert f"CoACD {said} on a 92-face mesh" in caplog.text
    # A crash may be the machine's, not the mesh's: it is not cached; a raise is.
    assert len(list((tmp_path / "cache").glob("*.npz"))) == (0 if "crashed" in said else 1)


def test_a_script_without_a_main_guard_gets_coacd_pieces_and_runs_once(tmp_path):
    path = export_mesh(_l_shape(), tmp_path / "bracket.ply", units="mm")
    script = tmp_path / "onboard.py"
    script.write_text(textwrap.dedent(f"""\
        import logging
        from ove6d.objects.library import load_user_object
        from ove6d.symmetry import Symmetry

        logging.basicConfig(level=logging.WARNING)
        print("top-level code ran")
        obj = load_user_object({str(path)!r}, units="mm", symmetry=Symmetry.none(),
                               cache_dir={str(tmp_path / "cache")!r})
        print("pieces", len(obj.collision_parts))
        """))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("top-level code ran") == 1
    assert "CoACD" not in done.stderr  # no fallback warning
    assert int(done.stdout.split("pieces")[1]) >= 2  # CoACD's pieces of the L, not one hull


def test_the_hulls_of_the_parts_ignore_duplicate_faces_and_flat_parts():
    box = trimesh.creation.box((0.02, 0.02, 0.02))
    flat = trimesh.Trimesh([[0.1, 0, 0], [0.2, 0, 0], [0.1, 0.1, 0], [0.2, 0.1, 0]],
                           [[0, 1, 2], [1, 3, 2]])
    twice = trimesh.Trimesh(box.vertices, np.concatenate([box.faces, box.faces]), process=False)
    hulls = collision._hulls_of_parts(trimesh.util.concatenate([twice, flat]))
    assert len(hulls) == 1 and hulls[0].volume == pytest.approx(box.volume)
