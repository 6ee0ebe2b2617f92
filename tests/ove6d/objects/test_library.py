import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ove6d.objects.families import TABLETOP_FAMILIES
from ove6d.objects.library import (
    FAMILIES,
    HELDOUT_FAMILIES,
    NETWORK_FAMILIES,
    TRAIN_FAMILIES,
    family_set,
    make_object,
    object_key,
    split_keys,
    split_of,
)


def test_thirty_network_families_ten_tabletop_ones_and_two_held_out():
    assert len(NETWORK_FAMILIES) >= 30 and len(TRAIN_FAMILIES) >= 10
    assert len(HELDOUT_FAMILIES) >= 2
    assert not set(HELDOUT_FAMILIES) & set(NETWORK_FAMILIES)
    assert set(TRAIN_FAMILIES) <= set(NETWORK_FAMILIES)
    assert set(NETWORK_FAMILIES) | set(HELDOUT_FAMILIES) == set(FAMILIES)
    # The tabletop families keep their place: family order is public.
    assert list(FAMILIES)[:len(TABLETOP_FAMILIES)] == list(TABLETOP_FAMILIES)
    assert family_set("network") == NETWORK_FAMILIES
    assert family_set("tabletop") == TRAIN_FAMILIES
    with pytest.raises(ValueError, match="family set"):
        family_set("all")


def test_splits_are_disjoint_and_cover_every_training_family():
    train = set(split_keys("train", 8))
    val, test = set(split_keys("val", 2)), set(split_keys("test", 2))
    assert not train & val and not train & test and not val & test
    assert {f for f, _ in test} == set(TRAIN_FAMILIES)
    assert all(split_of(f, s) == "test" for f, s in test)
    heldout = split_keys("heldout", 2)
    assert {f for f, _ in heldout} == set(HELDOUT_FAMILIES)
    assert not {f for f, _ in train} & set(HELDOUT_FAMILIES)


def test_metadata_is_json_and_consistent():
    obj = make_object("can", 9)
    meta = json.loads(json.dumps(obj.metadata()))
    assert meta["name"] == "can-00009" and meta["family"] == "can"
    assert meta["symmetry"] == "continuous"
    assert meta["mass_kg"] == pytest.approx(obj.density_kg_m3 * meta["volume_m3"])
    bop = obj.symmetry.to_bop()
    assert bop["symmetries_continuous"][0]["axis"] == pytest.approx([0.0, 0.0, 1.0])
    assert len(bop["symmetries_discrete"]) == 1  # the end-over-end flip


def test_bad_keys_raise():
    with pytest.raises(ValueError, match="unknown family"):
        make_object("teapot", 0)
    with pytest.raises(ValueError, match="seed"):
        make_object("can", -1)
    with pytest.raises(ValueError, match="unknown split"):
        split_keys("holdout", 1)


def test_same_object_in_another_process():
    # Seeds hash the family name with crc32, not Python's per-process salted hash().
    code = "from ove6d.objects.library import make_object; print(make_object('blob', 5).mesh_hash)"
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    other = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           check=True, cwd=Path(__file__).parents[3]).stdout.strip()
    assert other == make_object("blob", 5).mesh_hash


def test_object_names_read_back_as_family_and_seed():
    for family, seed in split_keys("test", 1):
        assert object_key(make_object(family, seed).name) == (family, seed)
    for name in ("drill", "bottle-9", "bottle-0000x", "sofa-00001", "-00001"):
        assert object_key(name) is None
