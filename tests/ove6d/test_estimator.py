import json
from dataclasses import replace

import numpy as np
import pytest

from ove6d.camera import Camera
from ove6d.codebook import build_codebook
from ove6d.codebook_db import CodebookDatabase
from ove6d.estimator import EstimatorConfig, PoseEstimate, PoseEstimator
from ove6d.mesh import ObjectModel
from ove6d.metrics import add_or_adds_error, translation_error
from ove6d.network import build_network
from ove6d.objects.library import make_object
from ove6d.pretrained import load_pretrained
from ove6d.render import MeshRenderer
from ove6d.transforms import random_rotations

OBJECTS = [("blob", 9), ("tool", 19), ("mug", 9)]  # asymmetric, 2-fold, held-out family
CAMERA = Camera.linemod()


@pytest.fixture(scope="module")
def scene():
    network = load_pretrained()
    objects = [make_object(f, s) for f, s in OBJECTS]
    codebooks = {o.name: build_codebook(network, o, views=500) for o in objects}
    renderer = MeshRenderer([o.mesh for o in objects])
    yield network, objects, codebooks, renderer
    renderer.close()


def _queries(objects, renderer, seed, count=2):
    """Single-object renders (depth, mask, R, t) at random poses 0.5-0.9 m away."""
    rng = np.random.default_rng(seed)
    for i, obj in enumerate(objects):
        for R in random_rotations(rng, count):
            t = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), rng.uniform(0.5, 0.9)])
            frame = renderer.render(CAMERA, R[None], t[None], [i])
            yield obj, frame.depth_m, frame.mask(i), R, t


def _add(estimate_R, estimate_t, obj, R, t):
    return add_or_adds_error(estimate_R, estimate_t, R, t, obj.mesh.vertices, obj.symmetry)


def test_perfect_queries_are_recovered_within_a_tenth_of_the_diameter_with_icp(scene):
    network, objects, codebooks, renderer = scene
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        for obj, depth, mask, R, t in _queries(objects, renderer, seed=1):
            result = estimator.estimate_one(depth, CAMERA, obj.name, mask)
            assert result.ok and 0.9 < result.score <= 1.0
            assert _add(result.R_obj2cam, result.t_obj2cam_m, obj, R, t) < 0.1 * obj.diameter_m
            assert len(result.hypotheses) == 5
            ratios = [h.outlier_ratio for h in result.hypotheses]
            assert ratios == sorted(ratios)


def test_a_pose_explains_its_objects_pixels_and_no_others(scene):
    network, objects, codebooks, renderer = scene
    obj, depth, mask, R, t = next(_queries(objects, renderer, seed=5))
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        estimate = estimator.estimate_one(depth, CAMERA, obj.name, mask)
        assert estimate.ok
        half = mask & (np.arange(mask.shape[1]) < np.nonzero(mask.any(axis=0))[0].mean())[None]
        explained, none = estimator.explained(
            depth, CAMERA, [estimate, PoseEstimate(obj.name, "no_valid_depth")], 0.05)
        with pytest.raises(ValueError, match="inlier_factor"):
            estimator.explained(depth, CAMERA, [estimate], 0.0)
    assert (explained & mask).sum() > 0.9 * mask.sum()  # the whole object, not just a half
    assert (explained & ~half).sum() > 0.4 * mask.sum()
    assert not (explained & ~mask).sum() > 0.02 * mask.sum()  # nothing around it
    assert not none.any()


def test_location_refinement_beats_the_initial_location(scene):
    network, objects, codebooks, renderer = scene
    initial, refined = [], []
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="off")) as estimator:
        for obj, depth, mask, _, t in _queries(objects, renderer, seed=2):
            result = estimator.estimate_one(depth, CAMERA, obj.name, mask)
            initial.append(translation_error(result.t_init_m, t) / obj.diameter_m)
            refined.append(translation_error(result.t_obj2cam_m, t) / obj.diameter_m)
    # The median depth sits on the visible surface, in front of the centre: t_init is biased.
    assert np.median(initial) > 0.1
    assert np.median(refined) < 0.3 * np.median(initial)


def test_several_objects_in_one_call_keep_their_order(scene):
    network, objects, codebooks, renderer = scene
    R = random_rotations(np.random.default_rng(3), 3)
    t = np.array([[-0.15, 0.0, 0.8], [0.0, 0.05, 0.8], [0.15, 0.0, 0.8]])
    frame = renderer.render(CAMERA, R, t)
    targets = [(o.name, frame.mask(i)) for i, o in enumerate(objects)][::-1]
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        results = estimator.estimate(frame.depth_m, CAMERA, targets)
        again = estimator.estimate(frame.depth_m, CAMERA, targets)
    assert [r.object_id for r in results] == [o.name for o in objects][::-1]
    for result, i in zip(results, [2, 1, 0]):
        assert _add(result.R_obj2cam, result.t_obj2cam_m, objects[i], R[i], t[i]) < \
            0.1 * objects[i].diameter_m
        assert set(result.timings_ms) >= {"preprocess", "encode", "retrieve", "inplane",
                                          "verify", "refine", "select", "icp", "total"}
    for a, b in zip(results, again):  # deterministic
        np.testing.assert_array_equal(a.hypotheses[0].R_obj2cam, b.hypotheses[0].R_obj2cam)
        np.testing.assert_allclose(a.R_obj2cam, b.R_obj2cam, atol=1e-9)
        np.testing.assert_allclose(a.t_obj2cam_m, b.t_obj2cam_m, atol=1e-9)


def test_paper_cascade_without_search_and_with_icp_before_selection_runs(scene):
    network, objects, codebooks, renderer = scene
    config = EstimatorConfig(inplane_search_deg=0, verification="network", icp="before",
                             topk=10, top_p=3, top_p_more=0, location="paper")
    obj, depth, mask, _, _ = next(_queries(objects, renderer, seed=4, count=1))
    with PoseEstimator(network, codebooks, config) as estimator:
        result = estimator.estimate_one(depth, CAMERA, obj.name, mask)
    assert result.ok and len(result.hypotheses) == 3
    assert np.allclose(result.R_obj2cam @ result.R_obj2cam.T, np.eye(3), atol=1e-6)


def test_poses_come_back_in_the_mesh_frame_wherever_its_origin_is(scene):
    network, objects, _, _ = scene
    shifted = objects[0].mesh.copy()
    shifted.apply_translation([0.04, -0.03, 0.02])  # origin off the object, as in CAD files
    obj = ObjectModel("shifted", shifted, objects[0].symmetry)
    R = random_rotations(np.random.default_rng(7), 1)[0]
    t = np.array([0.03, 0.02, 0.7])
    with MeshRenderer([shifted]) as renderer:
        frame = renderer.render(CAMERA, R[None], t[None])
    codebooks = {"shifted": build_codebook(network, obj, views=500)}
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        result = estimator.estimate_one(frame.depth_m, CAMERA, "shifted", frame.mask(0))
    assert _add(result.R_obj2cam, result.t_obj2cam_m, obj, R, t) < 0.1 * obj.diameter_m


def test_inf_and_nan_depth_pixels_count_as_missing(scene):
    network, objects, codebooks, renderer = scene
    obj, depth, mask, R, t = next(_queries(objects, renderer, seed=8, count=1))
    holes = depth.copy()
    rows = np.argwhere(mask)
    holes[tuple(rows[::7].T)] = np.inf
    holes[tuple(rows[3::7].T)] = np.nan
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        result = estimator.estimate_one(holes, CAMERA, obj.name, mask)
    assert result.ok and np.all(np.isfinite(result.t_obj2cam_m))
    assert _add(result.R_obj2cam, result.t_obj2cam_m, obj, R, t) < 0.1 * obj.diameter_m


def test_unusable_masks_give_a_status_not_a_pose(scene):
    network, objects, codebooks, renderer = scene
    obj, depth, mask, _, _ = next(_queries(objects, renderer, seed=5, count=1))
    tiny = np.zeros_like(mask)
    v, u = np.argwhere(mask)[0]
    tiny[v, u] = True
    holes = depth.copy()
    holes[mask] = np.nan  # a sensor with no reading on the object
    with PoseEstimator(network, codebooks) as estimator:
        results = estimator.estimate(depth, CAMERA, [(obj.name, np.zeros_like(mask)),
                                                      (obj.name, tiny)])
        no_depth = estimator.estimate_one(holes, CAMERA, obj.name, mask)
    assert [r.status for r in results] == ["empty_mask", "mask_too_small"]
    assert no_depth.status == "no_valid_depth"
    for r in [*results, no_depth]:
        assert not r.ok and r.R_obj2cam is None and r.t_obj2cam_m is None and r.score == 0.0


@pytest.mark.parametrize("scale, hint", [(1000.0, "millimetres read as metres"),
                                         (1e30, "check the depth"), (1e-3, "metres scaled")])
def test_depth_in_the_wrong_units_is_implausible_not_ok(scene, scale, hint):
    network, objects, codebooks, renderer = scene
    obj, depth, mask, _, _ = next(_queries(objects, renderer, seed=5, count=1))
    with PoseEstimator(network, codebooks) as estimator:
        result = estimator.estimate_one(depth * scale, CAMERA, obj.name, mask)
    assert result.status == "implausible_depth" and not result.ok and not result.has_pose
    assert hint in result.message and "outside the camera's range" in result.message


def test_poses_below_min_score_are_low_confidence_but_returned(scene):
    network, objects, codebooks, renderer = scene
    obj, depth, mask, R, t = next(_queries(objects, renderer, seed=1, count=1))
    wrong = depth.copy()
    wrong[mask] += np.random.default_rng(0).uniform(-0.3, 0.3, mask.sum()).astype(np.float32)
    with PoseEstimator(network, codebooks, EstimatorConfig(min_score=0.5)) as estimator:
        good = estimator.estimate_one(depth, CAMERA, obj.name, mask)
        noisy = estimator.estimate_one(wrong, CAMERA, obj.name, mask)
    assert good.ok and good.score >= 0.5
    assert noisy.status == "low_confidence" and not noisy.ok and noisy.has_pose
    assert noisy.score < 0.5 and "min_score" in noisy.message
    text = json.dumps(noisy.to_json(), allow_nan=False)  # strict JSON
    assert json.loads(text)["status"] == "low_confidence"


def test_agreement_is_the_score_at_the_outlier_factor_and_stricter_below_it(scene):
    network, objects, codebooks, renderer = scene
    obj, depth, mask, R, t = next(_queries(objects, renderer, seed=3, count=1))
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        found = estimator.estimate_one(depth, CAMERA, obj.name, mask)
        assert found.ok

        def agree(estimate, inlier_factor):
            return estimator.agreements(depth, CAMERA, [(mask, estimate)], inlier_factor)[0]

        assert agree(found, 0.1) == pytest.approx(found.score)
        exact = replace(found, R_obj2cam=R, t_obj2cam_m=t)
        assert agree(exact, 0.02) > 0.9  # window resampling
        # 5 % of the diameter further away: within the score's 10 %, not within 2 %
        farther = replace(exact, t_obj2cam_m=t * (1 + 0.05 * obj.diameter_m / t[2]))
        assert agree(farther, 0.1) > 0.9
        assert agree(farther, 0.02) < 0.2
        assert agree(PoseEstimate(obj.name, "no_depth"), 0.05) == 0.0
        with pytest.raises(ValueError, match="inlier_factor"):
            agree(found, 0.0)


def test_to_json_writes_null_for_non_finite_numbers():
    result = PoseEstimate("x", "implausible_pose", t_init_m=np.array([0.0, np.nan, np.inf]),
                          timings_ms={"total": float("nan")})
    data = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert data["t_init_m"] == [0.0, None, None] and data["timings_ms"]["total"] is None


def test_bad_inputs_raise_clear_errors(scene):
    network, objects, codebooks, renderer = scene
    obj, depth, mask, _, _ = next(_queries(objects, renderer, seed=6, count=1))
    with PoseEstimator(network, codebooks) as estimator:
        with pytest.raises(ValueError, match="mask of .* has shape"):
            estimator.estimate_one(depth, CAMERA, obj.name, mask[:-1])
        with pytest.raises(ValueError, match="depth_m has shape"):
            estimator.estimate_one(depth[:, :-1], CAMERA, obj.name, mask)
        with pytest.raises(ValueError, match="negative"):
            estimator.estimate_one(-depth, CAMERA, obj.name, mask)
        with pytest.raises(TypeError, match="bool or integer"):
            estimator.estimate_one(depth, CAMERA, obj.name, mask.astype(np.float32))
        with pytest.raises(ValueError, match="unknown object id 'nope'"):
            estimator.estimate_one(depth, CAMERA, "nope", mask)
    with pytest.raises(ValueError, match="singular"):
        Camera.from_K(np.array([[0.0, 0, 320], [0, 500, 240], [0, 0, 1]]), 640, 480)
    with pytest.raises(ValueError, match="3x3"):
        Camera.from_K(np.eye(4), 640, 480)
    with pytest.raises(ValueError, match="top_p"):
        EstimatorConfig(topk=3, top_p=5)
    with pytest.raises(ValueError, match="icp must be"):
        EstimatorConfig(icp="sometimes")
    with pytest.raises(ValueError, match="inplane_search_deg must lie in"):
        EstimatorConfig(inplane_search_deg=0.001)  # would score 360 000 angles per view
    with pytest.raises(ValueError, match="inplane_search_deg must be finite"):
        EstimatorConfig(inplane_search_deg=float("nan"))
    with pytest.raises(ValueError, match="render_margin must be finite"):
        EstimatorConfig(render_margin=float("inf"))
    with pytest.raises(ValueError, match="render_size must lie in"):
        EstimatorConfig(render_size=100_000)
    with pytest.raises(ValueError, match="icp_starts must lie in"):
        EstimatorConfig(icp_starts=0)
    with pytest.raises(ValueError, match="renderer_objects must lie in"):
        EstimatorConfig(renderer_objects=0)
    with pytest.raises(TypeError, match="topk must be int"):
        EstimatorConfig(topk=5.0)


def test_codebooks_of_other_weights_are_refused(scene, tmp_path):
    network, objects, _, _ = scene
    other = build_network(network.config)
    other.weights_id = "someone-elses"
    db = CodebookDatabase(tmp_path / "db")
    db.add(other, objects[0], views=20)
    with pytest.raises(ValueError, match="made with weights someone-elses"):
        PoseEstimator(network, db).codebook(objects[0].name)
    with pytest.raises(ValueError, match="made with weights someone-elses"):
        PoseEstimator(network, {objects[0].name: db.open(objects[0].name)})


@pytest.mark.parametrize("query", ["estimate_one", "retrieval_similarity"])
def test_a_changed_database_codebook_opens_and_is_refused_on_its_first_query(scene, tmp_path,
                                                                             query):
    network, objects, _, renderer = scene
    obj = objects[0]
    db = CodebookDatabase(tmp_path / "db")
    db.add(network, obj, views=20)
    path = db.version(obj.name) / "embeddings.npy"
    embeddings = np.load(path)
    embeddings[3] = -embeddings[3]
    np.save(path, embeddings)
    _, depth, mask, _, _ = next(_queries(objects, renderer, seed=3))
    calls = {"estimate_one": lambda e: e.estimate_one(depth, CAMERA, obj.name, mask),
             "retrieval_similarity": lambda e: e.retrieval_similarity(depth, CAMERA,
                                                                      [(obj.name, mask)])}
    with PoseEstimator(network, db) as estimator:
        estimator.prepare([obj.name])  # opening (and its renderer) defers the check
        with pytest.raises(ValueError, match="embeddings.npy: checksum mismatch"):
            calls[query](estimator)


def _half_hidden(objects, seed, count=3):
    """Renders (obj, depth, mask, R, t) of each object about half hidden behind a board
    10 cm in front of it."""
    import trimesh

    wall = trimesh.creation.box((0.2, 0.3, 0.01))
    rng = np.random.default_rng(seed)
    for obj in objects:
        with MeshRenderer([obj.mesh, wall]) as renderer:
            for R in random_rotations(rng, count):
                t = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04),
                              rng.uniform(0.6, 0.8)])
                t_wall = t + [-0.1, 0.0, -0.1]  # its edge crosses the target: hides about half
                frame = renderer.render(CAMERA, np.stack([R, np.eye(3)]), np.stack([t, t_wall]))
                mask = frame.mask(0)
                whole = renderer.render(CAMERA, R[None], t[None], [0]).mask(0)
                assert 0.2 < mask.sum() / whole.sum() < 0.8
                yield obj, frame.depth_m, mask, R, t


def test_occlusion_aware_location_beats_the_papers_on_half_hidden_objects(scene):
    network, objects, codebooks, _ = scene
    errors = {"paper": [], "occlusion-aware": []}
    for obj, depth, mask, _, t in _half_hidden(objects, seed=5):
        for location in errors:
            config = EstimatorConfig(icp="off", location=location)
            with PoseEstimator(network, codebooks, config) as estimator:
                result = estimator.estimate_one(depth, CAMERA, obj.name, mask)
            errors[location].append(translation_error(result.t_obj2cam_m, t) / obj.diameter_m)
    assert np.median(errors["occlusion-aware"]) < 0.7 * np.median(errors["paper"]), errors


def test_more_hypotheses_are_tried_only_when_none_of_the_p_fits(scene):
    network, objects, codebooks, _ = scene
    plain = EstimatorConfig(icp="off", top_p_more=0)
    more = EstimatorConfig(icp="off", top_p_more=20, more_above_ratio=0.1)
    tried = []
    with PoseEstimator(network, codebooks, plain) as a, PoseEstimator(network, codebooks,
                                                                      more) as b:
        for obj, depth, mask, _, _ in _half_hidden(objects, seed=6, count=2):
            first = a.estimate_one(depth, CAMERA, obj.name, mask)
            second = b.estimate_one(depth, CAMERA, obj.name, mask)
            assert len(first.hypotheses) == 5
            fits = first.hypotheses[0].outlier_ratio <= 0.1
            assert len(second.hypotheses) == (5 if fits else 20)
            # The first P are the same hypotheses; the extra ones can only lower the best ratio.
            assert second.hypotheses[0].outlier_ratio <= first.hypotheses[0].outlier_ratio + 1e-12
            tried.append(not fits)
    assert any(tried)  # the board makes some targets need more than the P


def test_icp_starts_from_several_hypotheses_only_when_none_fits(scene):
    """When the best hypothesis fits, ICP refines it alone; when none fits, ICP from each of
    the best ``icp_starts`` makes the depth agree at least as well as from the selected one
    alone, or stops at a pose that fits, and finds right poses the selected one misses."""
    network, objects, codebooks, _ = scene
    one = EstimatorConfig(icp="after", icp_starts=1)
    many = EstimatorConfig(icp="after", icp_starts=20)
    right = {"one": 0, "many": 0}
    unfit = 0
    with PoseEstimator(network, codebooks, one) as a, PoseEstimator(network, codebooks,
                                                                    many) as b:
        for obj, depth, mask, R, t in _half_hidden(objects, seed=6, count=4):
            first = a.estimate_one(depth, CAMERA, obj.name, mask)
            second = b.estimate_one(depth, CAMERA, obj.name, mask)
            if first.hypotheses[0].outlier_ratio <= 0.1:
                np.testing.assert_allclose(second.t_obj2cam_m, first.t_obj2cam_m, atol=1e-6)
            else:
                unfit += 1
                fitting_score = 1.0 - many.more_above_ratio  # a round that fits stops
                assert second.score >= min(first.score, fitting_score) - 1e-6
            for name, result in (("one", first), ("many", second)):
                right[name] += bool(_add(result.R_obj2cam, result.t_obj2cam_m, obj, R, t)
                                    < 0.1 * obj.diameter_m)
    assert unfit >= 2
    assert right["many"] > right["one"], right  # 9 against 5 of 12 when written


def test_icp_from_many_starts_in_rounds_stops_once_one_fits(scene, monkeypatch):
    """``icp_per_round``: ICP from the starts a few at a time, in their order, stopping after
    the round where one fits; the answer then fits, and otherwise it is the all-at-once one."""
    network, objects, codebooks, _ = scene
    calls = {"calls": 0}
    original = PoseEstimator._icp

    def counted(self, *args):
        calls["calls"] += 1
        return original(self, *args)

    monkeypatch.setattr(PoseEstimator, "_icp", counted)
    rounds = EstimatorConfig(icp="after", icp_starts=20, icp_per_round=3, icp_ppf_start=False)
    at_once = EstimatorConfig(icp="after", icp_starts=20, icp_per_round=0, icp_ppf_start=False)
    stopped = 0
    with PoseEstimator(network, codebooks, rounds) as a, PoseEstimator(network, codebooks,
                                                                       at_once) as b:
        for obj, depth, mask, _, _ in _half_hidden(objects, seed=6, count=4):
            calls["calls"] = 0
            first = a.estimate_one(depth, CAMERA, obj.name, mask)
            tried = calls["calls"]
            calls["calls"] = 0
            second = b.estimate_one(depth, CAMERA, obj.name, mask)
            assert tried <= calls["calls"] and (tried == calls["calls"] or tried % 3 == 0)
            if tried < calls["calls"]:  # stopped early: at a fitting pose
                stopped += 1
                assert 1.0 - first.score <= rounds.more_above_ratio + 1e-12
            else:
                np.testing.assert_allclose(first.t_obj2cam_m, second.t_obj2cam_m, atol=1e-9)
    assert stopped >= 1
    with pytest.raises(ValueError, match="icp_per_round"):
        EstimatorConfig(icp_per_round=-1)


def test_the_renderer_grows_by_doubling_as_new_objects_appear(tmp_path, monkeypatch):
    """Objects arriving one at a time do not each recompile the hypothesis renderer: it grows to
    at least twice its size with more of the database's objects (O(log n) rebuilds)."""
    from ove6d import estimator as estimator_module

    network = build_network("tiny")
    network.weights_id = "tiny-test"
    db = CodebookDatabase(tmp_path / "db")
    families = ("box", "can", "blob", "bowl", "bottle", "jar", "cup", "superquadric")
    for family in families:
        db.add(network, make_object(family, 1), views=8)
    sizes = []

    class CountingRenderer(MeshRenderer):
        def __init__(self, meshes, *args):
            sizes.append(len(meshes))
            super().__init__(meshes, *args)

    monkeypatch.setattr(estimator_module, "MeshRenderer", CountingRenderer)
    with PoseEstimator(network, db) as estimator:
        for object_id in sorted(db.ids()):
            estimator.prepare([object_id])
    assert sizes == [1, 2, 4, 8]  # 4 builds for 8 objects, each at least twice the last


def test_the_renderer_keeps_at_most_renderer_objects_the_most_recent_first(scene, tmp_path):
    """Its memory is bounded: past ``renderer_objects`` meshes a rebuild keeps the objects just
    asked for and the most recently estimated, and a frame of more objects still gets all."""
    network, objects, codebooks, renderer = scene
    db = CodebookDatabase(tmp_path / "db")
    for family in ("box", "can", "bowl", "bottle", "jar"):
        db.add(network, make_object(family, 1), views=8)
    ids = sorted(db.ids())
    with PoseEstimator(network, db, EstimatorConfig(renderer_objects=3)) as estimator:
        held = []
        for object_id in ids:
            estimator.prepare([object_id])
            held.append(estimator.rendered_object_ids)
        assert all(len(h) <= 3 for h in held)
        assert held[-1] == tuple(sorted(ids[-3:]))  # the last three asked for
        estimator.prepare(ids[:2])
        assert set(ids[:2]) | {ids[-1]} == set(estimator.rendered_object_ids)
    R = random_rotations(np.random.default_rng(3), 3)
    t = np.array([[-0.15, 0.0, 0.8], [0.0, 0.05, 0.8], [0.15, 0.0, 0.8]])
    frame = renderer.render(CAMERA, R, t)
    targets = [(o.name, frame.mask(i)) for i, o in enumerate(objects)]
    config = EstimatorConfig(icp="off", renderer_objects=1)
    with PoseEstimator(network, codebooks, config) as small, PoseEstimator(network,
                                                                            codebooks) as large:
        results = small.estimate(frame.depth_m, CAMERA, targets)
        assert small.rendered_object_ids == tuple(sorted(o.name for o in objects))
        expected = large.estimate(frame.depth_m, CAMERA, targets)
    for a, b in zip(results, expected):
        np.testing.assert_allclose(a.t_obj2cam_m, b.t_obj2cam_m, atol=1e-9)


def test_a_point_pair_feature_pose_starts_icp_first_only_where_no_hypothesis_fits(scene,
                                                                                  monkeypatch):
    network, objects, codebooks, renderer = scene
    calls = []
    original = PoseEstimator._ppf_poses

    def counted(self, window, codebook):
        calls.append(codebook.object_id)
        return original(self, window, codebook)

    monkeypatch.setattr(PoseEstimator, "_ppf_poses", counted)
    queries = list(_half_hidden(objects, seed=6, count=4))
    with PoseEstimator(network, codebooks, EstimatorConfig(top_p_more=0)) as p_alone:
        unfit = sum(p_alone.estimate_one(depth, CAMERA, obj.name, mask).hypotheses[0]
                    .outlier_ratio > EstimatorConfig().more_above_ratio
                    for obj, depth, mask, _, _ in queries)  # where none of the P fits
    assert unfit >= 1
    recall = {}
    for ppf in (False, True):
        config = EstimatorConfig(icp="after", icp_ppf_start=ppf)
        right = 0
        with PoseEstimator(network, codebooks, config) as estimator:
            for obj, depth, mask, R, t in queries:
                found = estimator.estimate_one(depth, CAMERA, obj.name, mask)
                right += _add(found.R_obj2cam, found.t_obj2cam_m, obj, R, t) < 0.1 * obj.diameter_m
        recall[ppf] = right / len(queries)
        assert len(calls) == (unfit if ppf else 0)
        calls.clear()
    assert recall[True] >= recall[False]


def test_the_next_hypotheses_are_made_only_where_the_ppf_search_ends_above_accept_ratio(
        scene, monkeypatch):
    """With the PPF start the extra hypotheses (``top_p_more``) come after ICP from the PPF
    poses and the P, only where that search ends above ``accept_ratio``; without the PPF
    start they come wherever none of the P fits, as before."""
    network, objects, codebooks, _ = scene
    made = []
    original = PoseEstimator._with_more

    def counted(self, *args):
        made.append(1)
        return original(self, *args)

    monkeypatch.setattr(PoseEstimator, "_with_more", counted)
    queries = list(_half_hidden(objects, seed=6, count=4))
    with PoseEstimator(network, codebooks, EstimatorConfig(top_p_more=0)) as p_alone:
        unfit = sum(p_alone.estimate_one(depth, CAMERA, obj.name, mask).hypotheses[0]
                    .outlier_ratio > EstimatorConfig().more_above_ratio
                    for obj, depth, mask, _, _ in queries)
    counts = {}
    for name, config in (("never", EstimatorConfig(icp="after", accept_ratio=1.0)),
                         ("always", EstimatorConfig(icp="after", accept_ratio=0.0)),
                         ("default", EstimatorConfig(icp="after")),
                         ("no ppf", EstimatorConfig(icp="after", icp_ppf_start=False))):
        made.clear()
        with PoseEstimator(network, codebooks, config) as estimator:
            for obj, depth, mask, _, _ in queries:
                found = estimator.estimate_one(depth, CAMERA, obj.name, mask)
                if name == "never":  # the answer is one of the P, or an ICP result
                    assert len(found.hypotheses) == config.top_p
        counts[name] = len(made)
    assert counts["never"] == 0 and counts["always"] == unfit == counts["no ppf"] >= 1
    assert counts["default"] <= unfit


def test_point_pair_tables_are_kept_for_renderer_objects_objects_at_most(scene):
    network, objects, codebooks, renderer = scene
    config = EstimatorConfig(icp="after", renderer_objects=1, more_above_ratio=0.0)
    with PoseEstimator(network, codebooks, config) as estimator:  # nothing fits: PPF each time
        for obj, depth, mask, _, _ in _half_hidden(objects, seed=6, count=1):
            estimator.estimate_one(depth, CAMERA, obj.name, mask)
            assert list(estimator._ppf_models) == [obj.name]
