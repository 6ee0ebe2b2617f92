import json
import threading

import numpy as np
import pytest

import ove6d.codebook_db as codebook_db
from ove6d.codebook_db import CodebookDatabase
from ove6d.network import build_network
from ove6d.objects.library import make_object


@pytest.fixture(scope="module")
def network():
    net = build_network("tiny")
    net.weights_id = "test-weights"
    return net


class Killed(BaseException):
    """What a SIGKILL would do to a writer at that point: nothing after it runs."""


def _leftovers(db, object_id):
    folder = db.folder(object_id)
    return sorted(p.name for p in folder.iterdir() if p.name != "CURRENT" and p != db.version(object_id))


def test_add_remove_leaves_others_intact(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db")
    db.add(network, make_object("can", 3), views=12)
    db.add(network, make_object("mug", 3), views=12)
    before = np.array(db.open("mug-00003").embeddings)
    db.add(network, make_object("box", 3), views=12)
    db.remove("can-00003")
    assert [m["object_id"] for m in db.list()] == ["box-00003", "mug-00003"]
    np.testing.assert_array_equal(db.open("mug-00003").embeddings, before)
    with pytest.raises(ValueError, match="already"):
        db.add(network, make_object("box", 3), views=12)
    with pytest.raises(ValueError, match="unknown object id"):
        db.open("can-00003")
    with pytest.raises(ValueError, match="unknown object id"):
        db.remove("can-00003")
    assert sorted(p.name for p in (tmp_path / "db").iterdir()) == [".locks", "box-00003",
                                                                   "mug-00003"]


def test_ensure_builds_once_and_rebuilds_for_other_weights(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db")
    obj = make_object("jar", 3)
    assert db.ensure(network, obj, views=12)
    assert not db.ensure(network, obj, views=12)
    assert db.ensure(network, obj, views=16)  # other N
    other = build_network("tiny")
    other.weights_id = "other-weights"
    assert db.ensure(other, obj, views=16)
    assert db.open(obj.name, "other-weights").meta["views"] == 16
    assert _leftovers(db, obj.name) == []  # replaced versions are gone


def test_a_writer_killed_before_the_switch_leaves_the_old_codebook_live(tmp_path, network,
                                                                       monkeypatch):
    db = CodebookDatabase(tmp_path / "db")
    obj = make_object("can", 3)
    db.add(network, obj, views=12)
    old = np.array(db.open(obj.name).embeddings)

    def killed(*args, **kwargs):
        raise Killed

    monkeypatch.setattr(codebook_db, "write_atomically", killed)  # dies before CURRENT moves
    with pytest.raises(Killed):
        db.add(network, obj, views=20, overwrite=True)
    monkeypatch.undo()
    assert _leftovers(db, obj.name)  # the dead writer's complete but unused version
    np.testing.assert_array_equal(db.open(obj.name).embeddings, old)
    assert [m["views"] for m in db.list()] == [12] and db.problems() == {}
    assert db.ensure(network, obj, views=20)  # the next writer builds and cleans up
    assert db.open(obj.name).meta["views"] == 20 and _leftovers(db, obj.name) == []


def test_a_writer_killed_while_saving_its_first_version_leaves_nothing_listed(tmp_path, network,
                                                                             monkeypatch):
    db = CodebookDatabase(tmp_path / "db")
    obj = make_object("box", 3)
    db.add(network, make_object("mug", 3), views=12)
    real_save = np.save

    def save_then_die(path, array):
        real_save(path, array)
        if str(path).endswith("inplane_terms.npy"):
            raise Killed

    monkeypatch.setattr(np, "save", save_then_die)
    with pytest.raises(Killed):
        db.add(network, obj, views=12)
    monkeypatch.undo()
    assert [m["object_id"] for m in db.list()] == ["mug-00003"]
    assert "partial" in db.problems()[obj.name]
    with pytest.raises(ValueError, match="unknown object id"):
        db.open(obj.name)
    db.add(network, obj, views=12)  # a plain add is not refused by the debris
    assert db.open(obj.name).meta["views"] == 12 and _leftovers(db, obj.name) == []


def test_concurrent_adds_under_one_id_store_one_and_refuse_the_other(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db")
    outcomes = {}

    def add(family):
        obj = make_object(family, 3)
        obj = type(obj)("thing", obj.mesh, obj.symmetry)  # same id, different meshes
        try:
            CodebookDatabase(db.root).add(network, obj, views=30)
            outcomes[family] = "added"
        except ValueError as exc:
            outcomes[family] = str(exc)

    threads = [threading.Thread(target=add, args=(f,)) for f in ("can", "box")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(v == "added" for v in outcomes.values()) == [False, True]
    winner = next(f for f, v in outcomes.items() if v == "added")
    loser = next(f for f, v in outcomes.items() if v != "added")
    assert "already" in outcomes[loser]
    assert db.open("thing").meta["mesh_hash"] == make_object(winner, 3).mesh_hash


def test_readers_see_the_old_or_the_new_codebook_never_a_mix(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db")
    objects = [make_object(f, 3) for f in ("can", "box")]
    objects = [type(o)("thing", o.mesh, o.symmetry) for o in objects]
    db.add(network, objects[0], views=24)
    expected = {}
    for obj in objects:
        from ove6d.codebook import build_codebook

        expected[obj.mesh_hash] = build_codebook(network, obj, views=24).embeddings
    errors, seen = [], []
    stop = threading.Event()

    def read():
        while not stop.is_set():
            try:
                codebook = CodebookDatabase(db.root).open("thing")
                np.testing.assert_array_equal(codebook.embeddings,
                                              expected[codebook.meta["mesh_hash"]])
                seen.append(codebook.meta["mesh_hash"])
            except Exception as exc:  # any failure of a reader is the defect under test
                errors.append(repr(exc))

    reader = threading.Thread(target=read)
    reader.start()
    for i in range(6):
        db.add(network, objects[(i + 1) % 2], views=24, overwrite=True)
    stop.set()
    reader.join()
    assert errors == [] and len(seen) > 0


def test_a_version_deleted_while_it_is_opened_gives_one_whole_codebook(tmp_path, network,
                                                                        monkeypatch):
    # The race CI once hit: a reader resolved CURRENT, then a writer replaced that version and
    # deleted it while the reader was part way through its files. Here the writer runs at
    # exactly that moment (the first array mapped, its checksum not yet read): the reader gets
    # one version whole, never parts of two.
    from ove6d import codebook as codebook_module
    from ove6d.mesh import mesh_hash

    db = CodebookDatabase(tmp_path / "db")
    can, box = (make_object(f, 3) for f in ("can", "box"))
    db.add(network, type(can)("thing", can.mesh, can.symmetry), views=12)
    old_version, real_check, calls = db.version("thing"), codebook_module._check_file, []

    def check_after_a_writer(*args, **kwargs):
        if not calls:
            db.add(network, type(box)("thing", box.mesh, box.symmetry), views=12, overwrite=True)
        calls.append(1)
        return real_check(*args, **kwargs)

    monkeypatch.setattr(codebook_module, "_check_file", check_after_a_writer)
    codebook = db.open("thing")
    assert not old_version.exists() and db.version("thing") != old_version
    assert codebook.meta["mesh_hash"] == mesh_hash(codebook.model.mesh) == box.mesh_hash
    np.testing.assert_allclose(codebook.model.mesh.extents, box.mesh.extents, atol=1e-9)


def test_a_second_writer_waits_for_the_first_and_times_out(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db", lock_timeout_s=0.3)
    with db._writing("can-00003"):
        with pytest.raises(TimeoutError, match="another process"):
            CodebookDatabase(db.root, lock_timeout_s=0.3).add(network, make_object("can", 3),
                                                                views=12)
    db.add(network, make_object("can", 3), views=12)


def test_damaged_entries_are_named_and_do_not_hide_the_good_ones(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db")
    for family in ("can", "box", "mug"):
        db.add(network, make_object(family, 3), views=12)
    (db.version("box-00003") / "meta.json").write_text("")
    (db.version("mug-00003") / "meta.json").write_text("{}")
    assert [m["object_id"] for m in db.list()] == ["can-00003"]
    problems = db.problems()
    assert sorted(problems) == ["box-00003", "mug-00003"]
    assert all("meta.json: not an OVE6D codebook" in text for text in problems.values())
    with pytest.raises(ValueError, match="meta.json"):
        db.open("box-00003")
    assert db.ensure(network, make_object("box", 3), views=12)  # rebuilt
    assert "box-00003" not in db.problems()


def test_a_codebook_of_the_older_layout_is_rebuilt(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db")
    legacy = tmp_path / "db" / "can-00003"
    legacy.mkdir(parents=True)
    (legacy / "meta.json").write_text(json.dumps({"format": 2, "object_id": "can-00003"}))
    assert "older version" in db.problems()["can-00003"]
    assert db.ensure(network, make_object("can", 3), views=12)
    assert sorted(p.name for p in legacy.iterdir())[0] == "CURRENT"
    assert not (legacy / "meta.json").exists()


def test_bad_roots_and_ids_fail_before_anything_is_built(tmp_path, network, monkeypatch):
    def no_build(*args, **kwargs):
        raise AssertionError("built before checking")

    monkeypatch.setattr(codebook_db, "build_codebook", no_build)
    missing = CodebookDatabase(tmp_path / "missing")
    for call in (missing.list, missing.problems, lambda: missing.open("can-00003"),
                 lambda: missing.remove("can-00003")):
        with pytest.raises(FileNotFoundError, match="does not exist"):
            call()
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="is a file"):
        CodebookDatabase(tmp_path / "file").add(network, make_object("can", 3), views=12)
    obj = make_object("can", 3)
    for bad in ("x" * 300, ".hidden", "a/b", ""):
        with pytest.raises(ValueError, match="invalid object id"):
            CodebookDatabase(tmp_path / "db").add(network, type(obj)(bad, obj.mesh), views=12)
