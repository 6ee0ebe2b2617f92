import json

import cv2
import numpy as np
import pytest

from ove6d.inout import load_depth, load_mask, parse_intrinsics


def test_png_depth_is_millimetres_and_npy_is_metres(tmp_path):
    depth_mm = np.array([[0, 1000], [1234, 65535]], dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), depth_mm)
    np.testing.assert_allclose(load_depth(tmp_path / "d.png"), depth_mm / 1000.0, rtol=1e-6)
    np.testing.assert_allclose(load_depth(tmp_path / "d.png", 0.0001), depth_mm / 1e4, rtol=1e-6)
    np.save(tmp_path / "d.npy", np.array([[0.5, 0.0]], dtype=np.float32))
    np.testing.assert_allclose(load_depth(tmp_path / "d.npy"), [[0.5, 0.0]])


def test_bad_depth_files_are_refused(tmp_path):
    cv2.imwrite(str(tmp_path / "colour.png"), np.zeros((4, 4, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "eight.png"), np.zeros((4, 4), np.uint8))
    np.save(tmp_path / "objects.npy", np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="single-channel"):
        load_depth(tmp_path / "colour.png")
    with pytest.raises(ValueError, match="8-bit"):
        load_depth(tmp_path / "eight.png")
    with pytest.raises(ValueError, match="not a plain .npy"):
        load_depth(tmp_path / "objects.npy")
    with pytest.raises(FileNotFoundError):
        load_depth(tmp_path / "missing.png")


def test_masks_from_binary_and_instance_images(tmp_path):
    labels = np.array([[0, 1], [2, 255]], dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "m.png"), labels)
    np.testing.assert_array_equal(load_mask(tmp_path / "m.png"), labels != 0)
    np.testing.assert_array_equal(load_mask(tmp_path / "m.png", label=2), labels == 2)


def test_intrinsics_from_numbers_or_json(tmp_path):
    K, _ = parse_intrinsics("572.4,573.6,325.3,242.0")
    assert K[0, 0] == 572.4 and K[1, 2] == 242.0 and K[2, 2] == 1.0
    (tmp_path / "bop.json").write_text(json.dumps({"fx": 1.0, "fy": 2.0, "cx": 3.0, "cy": 4.0,
                                                   "width": 640, "depth_scale": 0.1}))
    K, extra = parse_intrinsics(str(tmp_path / "bop.json"))
    assert K[1, 1] == 2.0 and extra["depth_scale"] == 0.1
    (tmp_path / "k.json").write_text(json.dumps({"K": [1, 0, 3, 0, 2, 4, 0, 0, 1]}))
    assert parse_intrinsics(str(tmp_path / "k.json"))[0][0, 2] == 3.0
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(ValueError, match="malformed JSON"):
        parse_intrinsics(str(tmp_path / "bad.json"))
    with pytest.raises(ValueError, match="fx,fy,cx,cy"):
        parse_intrinsics("1,2,3")


@pytest.mark.parametrize("content", [b"", b"\x93NUMPY", b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f8', ",
                                     b"\x93NUMPY\x01\x00\xff\xff" + b"x" * 200, b"garbage"])
def test_empty_and_corrupt_npy_files_are_clear_errors(tmp_path, content):
    (tmp_path / "d.npy").write_bytes(content)
    with pytest.raises(ValueError, match="d.npy: not a plain .npy array"):
        load_depth(tmp_path / "d.npy")


def test_npy_headers_announcing_more_than_the_file_holds_are_refused_before_reading(tmp_path):
    np.save(tmp_path / "d.npy", np.ones((4, 4), np.float32))
    data = (tmp_path / "d.npy").read_bytes()
    (tmp_path / "short.npy").write_bytes(data[:-8])
    with pytest.raises(ValueError, match="truncated"):
        load_depth(tmp_path / "short.npy")
    with open(tmp_path / "huge.npy", "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "<f4", "fortran_order": False,
                                                 "shape": (200_000, 200_000)})
        f.write(b"\x00" * 64)
    with pytest.raises(ValueError, match="larger than"):
        load_depth(tmp_path / "huge.npy")


def test_png_announcing_a_huge_image_is_refused_before_decoding(tmp_path):
    cv2.imwrite(str(tmp_path / "d.png"), np.zeros((4, 4), np.uint16))
    data = bytearray((tmp_path / "d.png").read_bytes())
    data[16:24] = (100_000).to_bytes(4, "big") * 2  # IHDR width and height
    (tmp_path / "bomb.png").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="100000x100000 image is larger"):
        load_depth(tmp_path / "bomb.png")


@pytest.mark.parametrize("fields, text", [
    ({"fx": [572.4], "fy": 1, "cx": 1, "cy": 1}, "field 'fx' must be a number"),
    ({"fx": None, "fy": 1, "cx": 1, "cy": 1}, "field 'fx' must be a number"),
    ({"fx": True, "fy": 1, "cx": 1, "cy": 1}, "field 'fx' must be a number"),
    ({"K": "abc"}, "field 'K' must hold 9 numbers"),
    ({"K": [[1, 2], [3]]}, "field 'K' must hold 9 numbers"),
    ({"K": [1, 0, 0, 0, 1, 0, 0, 0, "1"]}, "field 'K' must hold 9 numbers"),
    ({"K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "depth_scale": "x"}, "field 'depth_scale' must be"),
    ({"K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "depth_scale": -1}, "field 'depth_scale' must be"),
    ({"K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "width": 640.5}, "field 'width' must be a positive"),
])
def test_intrinsics_fields_of_the_wrong_type_name_the_file_and_field(tmp_path, fields, text):
    (tmp_path / "K.json").write_text(json.dumps(fields))
    with pytest.raises(ValueError, match=f"K.json: {text}"):
        parse_intrinsics(str(tmp_path / "K.json"))


def test_non_finite_numbers_and_scales_are_refused(tmp_path):
    with pytest.raises(ValueError, match="finite"):
        parse_intrinsics("nan,1,2,3")
    np.save(tmp_path / "d.npy", np.ones((2, 2), np.float32))
    with pytest.raises(ValueError, match="depth scale"):
        load_depth(tmp_path / "d.npy", float("inf"))
