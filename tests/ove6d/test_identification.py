"""Identity by OVE6D's own evidence: which instance of a label image shows which object."""

import numpy as np
import pytest

from ove6d.camera import Camera
from ove6d.codebook import build_codebook
from ove6d.estimator import EstimatorConfig, PoseEstimate, PoseEstimator
from ove6d.identification import IdentifyConfig, identify, mask_extent_m, touching_pairs
from ove6d.metrics import add_or_adds_error
from ove6d.objects.library import make_object
from ove6d.pretrained import load_pretrained
from ove6d.render import MeshRenderer
from ove6d.transforms import random_rotations

CAMERA = Camera.linemod()


@pytest.fixture(scope="module")
def touching():
    """A bottle and a box side by side, touching in the image, 0.7 m away; a renderer."""
    network = load_pretrained()
    objects = [make_object("bottle", 3), make_object("box", 5)]
    codebooks = {o.name: build_codebook(network, o, views=500) for o in objects}
    renderer = MeshRenderer([o.mesh for o in objects])
    R, t = _touching_poses(objects)
    frame = renderer.render(CAMERA, R, t, [0, 1])
    yield network, objects, codebooks, frame
    renderer.close()


def _touching_poses(objects):
    """(2, 3, 3), (2, 3): the bottle's and the box's poses in the ``touching`` frame."""
    R = random_rotations(np.random.default_rng(4), 2)
    half = [0.35 * o.diameter_m for o in objects]
    return R, np.array([[-half[0], 0.0, 0.7], [half[1], 0.0, 0.7]])


def test_the_objects_touch_in_the_image(touching):
    *_, frame = touching
    a, b = frame.mask(0), frame.mask(1)
    grown = np.zeros_like(a)
    grown[:, 1:] |= a[:, :-1]
    grown[:, :-1] |= a[:, 1:]
    assert (grown & b).any()  # a pixel of one is next to a pixel of the other


def test_each_object_gets_its_own_instance_whatever_the_label_order(touching):
    network, objects, codebooks, frame = touching
    swapped = np.select([frame.labels == 1, frame.labels == 2], [2, 1], 0)  # box = 1
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, swapped, [o.name for o in objects])
    assert [f.instances for f in found] == [(2,), (1,)]
    assert all(f.estimate.has_pose and f.similarity > 0 for f in found)
    assert all(f.estimate.timings_ms["total"] >= f.estimate.timings_ms["identify"] >= 0
               for f in found)


@pytest.mark.parametrize(("contest_below", "rounds"), [(0.0, 2), (1.0, 0), (1.0, 2)])
def test_weak_objects_run_on_masks_others_took_and_every_pair_is_assigned_again(touching,
                                                                              contest_below,
                                                                              rounds):
    network, objects, codebooks, frame = touching
    config = IdentifyConfig(candidates=1, join_touching=False, contest_below=contest_below,
                            contest_rounds=rounds)
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, frame.labels,
                         [o.name for o in objects], config)
    assert [f.instances for f in found] == [(1,), (2,)]
    if contest_below and rounds:  # every agreement is below 1: each ran on the other's too
        assert all(sorted(f.tried) == [(1,), (2,)] for f in found)
    else:  # each ran on its most similar mask only, and that was its own
        assert [f.tried for f in found] == [((1,),), ((2,),)]


def test_contest_settings_out_of_range_are_refused():
    with pytest.raises(ValueError, match="contest_rounds"):
        IdentifyConfig(contest_rounds=-1)
    with pytest.raises(ValueError, match="contest_below"):
        IdentifyConfig(contest_below=1.5)


def test_the_answer_is_the_estimators_own_estimate_on_the_chosen_instance(touching):
    network, objects, codebooks, frame = touching
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, frame.labels, [o.name for o in objects])
        # Trials ran without ICP; the answer is the full cascade's (ICP sums in parallel: 1e-4)
        for f in found:
            own = estimator.estimate_one(frame.depth_m, CAMERA, f.object_id,
                                         f.mask(frame.labels))
            assert "icp" in f.estimate.timings_ms
            np.testing.assert_allclose(f.estimate.R_obj2cam, own.R_obj2cam, atol=1e-4)
            np.testing.assert_allclose(f.estimate.t_obj2cam_m, own.t_obj2cam_m, atol=1e-4)


def test_an_instance_wider_than_the_object_is_not_offered(touching):
    network, objects, codebooks, frame = touching
    merged = (frame.labels > 0).astype(np.int32)  # both objects in one instance
    extent = mask_extent_m(frame.depth_m, CAMERA, merged > 0)
    bottle = objects[0]
    assert extent > 1.0 * bottle.diameter_m
    with PoseEstimator(network, codebooks) as estimator:
        strict = identify(estimator, frame.depth_m, CAMERA, merged, [bottle.name],
                          IdentifyConfig(extent_slack=0.9 * extent / bottle.diameter_m))
    assert strict[0].instances == () and strict[0].estimate.status == "no_instance"


def test_one_instance_is_given_to_one_object_only(touching):
    network, objects, codebooks, frame = touching
    only_box = np.where(frame.labels == 2, 1, 0)
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, only_box, [o.name for o in objects])
    assert sorted(f.instances for f in found) == [(), (1,)]
    assert found[1].instances == (1,)  # the box's instance goes to the box


def test_labels_of_another_size_are_refused(touching):
    network, objects, codebooks, frame = touching
    with PoseEstimator(network, codebooks) as estimator, pytest.raises(ValueError, match="shape"):
        identify(estimator, frame.depth_m, CAMERA, frame.labels[:-1], [objects[0].name])


def test_settings_change_the_config_for_a_block_only(touching):
    network, objects, codebooks, frame = touching
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        with estimator.settings(icp="off", top_p=2):
            assert estimator.config.icp == "off" and estimator.config.top_p == 2
            quick = estimator.estimate_one(frame.depth_m, CAMERA, objects[0].name, frame.mask(0))
        assert estimator.config == EstimatorConfig(icp="after")
        assert "icp" not in quick.timings_ms and len(quick.hypotheses) == 2
        with pytest.raises(TypeError), estimator.settings(no_such_field=1):
            pass
        assert estimator.config == EstimatorConfig(icp="after")


def test_touching_pairs_on_a_hand_made_label_image():
    labels = np.array([[1, 1, 0, 0, 2],
                       [1, 0, 0, 0, 2],
                       [3, 3, 0, 4, 4]])
    assert touching_pairs(labels, gap_px=1) == [(1, 3), (2, 4)]
    assert touching_pairs(labels, gap_px=2) == [(1, 3), (2, 4), (3, 4)]  # 3 and 4: one gap


def test_a_mask_extent_is_at_most_the_diameter_and_a_box_diagonal_is_not(touching):
    *_, frame = touching
    objects = touching[1]
    for k, obj in enumerate(objects):
        mask = frame.mask(k)
        extent = mask_extent_m(frame.depth_m, CAMERA, mask)
        points = CAMERA.backproject(frame.depth_m, mask)
        box_diagonal = np.linalg.norm(points.max(axis=0) - points.min(axis=0))
        assert 0.5 * obj.diameter_m < extent <= 1.01 * obj.diameter_m < box_diagonal


@pytest.mark.parametrize("join", [True, False])
def test_an_object_split_in_two_instances_gets_both_when_joining(touching, join):
    network, objects, codebooks, frame = touching
    box = frame.mask(1)
    columns = np.nonzero(box.any(axis=0))[0]
    middle = (columns.min() + columns.max()) // 2
    split = np.zeros(box.shape, dtype=np.int32)
    split[box] = 1
    split[box & (np.arange(box.shape[1]) > middle)[None]] = 2  # the box's right half
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, split, [objects[1].name],
                         IdentifyConfig(join_touching=join, grow_share=1.0))[0]
    if join:
        assert found.instances == (1, 2) and found.estimate.ok
        np.testing.assert_array_equal(found.mask(split), box)
    else:
        assert len(found.instances) == 1 and found.agreement < 0.8


def _stripes(mask, cuts):
    """``mask`` cut in vertical stripes labelled 1, 2, ... left to right at ``cuts``, fractions
    of its width."""
    columns = np.nonzero(mask.any(axis=0))[0]
    edges = columns.min() + np.asarray(cuts) * (columns.max() + 1 - columns.min())
    stripe = np.digitize(np.arange(mask.shape[1]), edges) + 1
    return np.where(mask, stripe[None], 0).astype(np.int32)


@pytest.mark.parametrize("grow_share", [0.5, 1.0])
def test_an_object_split_in_three_takes_the_third_instance_its_pose_explains(touching,
                                                                             grow_share):
    network, objects, codebooks, frame = touching
    box = frame.mask(1)
    split = np.where(frame.labels == 1, 4, _stripes(box, [0.45, 0.85]))  # the bottle: 4
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, split, [objects[1].name],
                         IdentifyConfig(grow_share=grow_share))[0]
    if grow_share < 1:
        assert found.instances == (1, 2, 3) and found.estimate.ok  # not the bottle's 4
        np.testing.assert_array_equal(found.mask(split), box)
    else:  # pairs only: a part of the box left out
        assert len(found.instances) == 2 and found.mask(split).sum() < 0.95 * box.sum()


def test_unlabelled_pixels_the_pose_explains_join_the_mask_and_a_neighbour_does_not(touching):
    network, objects, codebooks, frame = touching
    box = frame.mask(1)
    stripes = _stripes(box, [0.85])  # its last 15 % in no instance
    labels = np.where(frame.labels == 1, 2, np.where(stripes == 2, 0, (stripes > 0).astype(int)))
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, labels, [objects[1].name])[0]
    assert found.instances == (1,) and found.estimate.ok  # the bottle's instance stays out
    assert found.unlabelled is not None
    assert found.unlabelled.sum() > 0.5 * (stripes == 2).sum()  # the render's edge is coarse
    assert not (found.unlabelled & ~box).any()
    assert (found.mask(labels) & box).sum() > 0.93 * box.sum()


@pytest.mark.parametrize("split_min", [0.1, 1.0])
def test_two_objects_merged_in_one_instance_are_split_by_the_first_ones_pose(touching,
                                                                             split_min):
    network, objects, codebooks, frame = touching
    merged = (frame.labels > 0).astype(np.int32)  # the segmenter merged bottle and box
    wide = mask_extent_m(frame.depth_m, CAMERA, merged > 0) / min(o.diameter_m for o in objects)
    config = IdentifyConfig(extent_slack=1.1 * wide, split_min=split_min)
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, merged, [o.name for o in objects],
                         config)
        on_true = [estimator.estimate_one(frame.depth_m, CAMERA, o.name, frame.mask(k))
                   for k, o in enumerate(objects)]
    if split_min == 1.0:  # off: the merged instance goes to one object, the other has none
        assert sorted(f.instances for f in found) == [(), (1,)]
        return
    assert [f.instances for f in found] == [(1,), (1,)]  # each a part of instance 1
    masks = [f.mask(merged) for f in found]
    assert not (masks[0] & masks[1]).any()
    for f, mask, own, obj, k in zip(found, masks, on_true, objects, range(2)):
        true = frame.mask(k)
        assert (mask & true).sum() / (mask | true).sum() > 0.9
        assert f.estimate.has_pose  # where its own true mask puts it
        assert add_or_adds_error(f.estimate.R_obj2cam, f.estimate.t_obj2cam_m, own.R_obj2cam,
                                 own.t_obj2cam_m, obj.mesh.vertices, obj.symmetry
                                 ) < 0.1 * obj.diameter_m
    np.testing.assert_array_equal(masks[0] | masks[1], merged > 0)  # shared, nothing lost
    assert all(f.removed is not None for f in found)


def test_a_split_share_out_of_range_is_refused():
    with pytest.raises(ValueError, match="split_min"):
        IdentifyConfig(split_min=0.0)


def test_a_mask_that_grows_takes_no_label_without_pixels(touching):
    network, objects, codebooks, frame = touching
    box = frame.mask(1)
    stripes = _stripes(box, [0.85])  # its last 15 % in no instance: the mask grows
    labels = np.where(frame.labels == 1, 1, np.where(stripes == 1, 3, 0))  # no label 2
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, labels, [objects[1].name])[0]
    assert found.unlabelled is not None  # it grew
    assert found.instances == (3,)


def test_a_prior_pose_keeps_the_instance_it_explains(touching):
    network, objects, codebooks, frame = touching
    R, t = _touching_poses(objects)
    bottle = objects[0]
    prior = PoseEstimate(bottle.name, "ok", R[0], t[0] + [0.0, 0.0, 0.002])  # moved 2 mm
    with PoseEstimator(network, codebooks, EstimatorConfig(icp="after")) as estimator:
        found, = identify(estimator, frame.depth_m, CAMERA, frame.labels, [bottle.name],
                          priors=[prior])
        fresh, = identify(estimator, frame.depth_m, CAMERA, frame.labels, [bottle.name])
    assert found.instances == (1,) and found.tried == ((1,),) and found.tracked
    assert not fresh.tracked
    assert found.agreement >= IdentifyConfig().track_min
    assert fresh.similarity > 0  # without a prior: ranked and tried as usual
    error = add_or_adds_error(found.estimate.R_obj2cam, found.estimate.t_obj2cam_m, R[0], t[0],
                              bottle.mesh.vertices, bottle.symmetry)
    assert error < 0.1 * bottle.diameter_m
    assert found.estimate.timings_ms["total"] >= found.estimate.timings_ms["identify"] >= 0


def test_an_object_whose_prior_lies_far_from_every_mask_gets_no_instance(touching):
    network, objects, codebooks, frame = touching
    R, t = _touching_poses(objects)
    far = [PoseEstimate(o.name, "ok", R[i], t[i] + [0.5, 0.0, 0.0])
           for i, o in enumerate(objects)]
    with PoseEstimator(network, codebooks) as estimator:
        found = identify(estimator, frame.depth_m, CAMERA, frame.labels,
                         [o.name for o in objects], priors=[far[0], None])
    assert found[0].instances == () and found[0].estimate.status == "no_instance"
    assert found[1].instances == (2,)  # no prior: the box is identified as before
    with PoseEstimator(network, codebooks) as estimator:
        near = identify(estimator, frame.depth_m, CAMERA, frame.labels, [objects[0].name],
                        IdentifyConfig(track_radius=10.0), priors=[far[0]])
    assert near[0].instances == (1,)  # within 10 diameters: offered, and it fits


def test_priors_must_be_one_per_object_and_tracking_settings_in_range(touching):
    network, objects, codebooks, frame = touching
    with PoseEstimator(network, codebooks) as estimator, \
            pytest.raises(ValueError, match="priors must be one per object"):
        identify(estimator, frame.depth_m, CAMERA, frame.labels, [o.name for o in objects],
                 priors=[None])
    box_pose = PoseEstimate(objects[1].name, "ok", np.eye(3), np.array([0.0, 0.0, 0.7]))
    with PoseEstimator(network, codebooks) as estimator, \
            pytest.raises(ValueError, match="is a pose of"):
        identify(estimator, frame.depth_m, CAMERA, frame.labels, [objects[0].name],
                 priors=[box_pose])
    with pytest.raises(ValueError, match="track_min"):
        IdentifyConfig(track_min=1.5)
    with pytest.raises(ValueError, match="track_radius"):
        IdentifyConfig(track_radius=0.0)
