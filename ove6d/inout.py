"""Reading the inputs of a pose query from files: depth images, masks and intrinsics.

Convention: depth comes back as float32 z-depth in metres (0 = no reading); masks as bool.
Nothing here executes code from a file (``np.load(allow_pickle=False)``, JSON, PNG).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

PNG_DEPTH_SCALE_M = 0.001  # the usual uint16 depth PNG stores millimetres
MAX_IMAGE_PIXELS = 100_000_000
"""Largest image (width × height) read: 10k × 10k, a few hundred MB; larger files are refused."""
MAX_JSON_BYTES = 1 << 20
IMAGE_SUFFIXES = (".png", ".tif", ".tiff")


def _read_array(path: str | Path, what: str) -> np.ndarray:
    """The array of an image or ``.npy`` file, its size checked before it is read."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        return _read_npy(path)
    if suffix in IMAGE_SUFFIXES:
        if suffix == ".png":
            _check_png_size(path)
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"{path}: unreadable image")
        if image.shape[0] * image.shape[1] > MAX_IMAGE_PIXELS:
            raise ValueError(f"{path}: {image.shape[1]}x{image.shape[0]} image is larger than "
                             f"{MAX_IMAGE_PIXELS} pixels")
        return image
    raise ValueError(f"{path}: {what} must be .png, .tif or .npy")


def _read_npy(path: Path) -> np.ndarray:
    """A plain (no pickle) ``.npy`` array whose header is checked against the file size and
    :data:`MAX_IMAGE_PIXELS` before any data is read."""
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, _, dtype = read_header(f, max_header_size=10_000)
            data_bytes = path.stat().st_size - f.tell()
    except Exception as exc:  # numpy raises ValueError, EOFError, SyntaxError, TokenError...
        raise ValueError(f"{path}: not a plain .npy array (bad header: {exc})") from exc
    if dtype.hasobject:
        raise ValueError(f"{path}: not a plain .npy array (it holds Python objects)")
    count = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if count > MAX_IMAGE_PIXELS:
        raise ValueError(f"{path}: array of shape {shape} is larger than {MAX_IMAGE_PIXELS} values")
    if count * dtype.itemsize > data_bytes:
        raise ValueError(f"{path}: truncated .npy ({data_bytes} bytes of data, shape {shape} "
                         f"needs {count * dtype.itemsize})")
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:
        raise ValueError(f"{path}: not a plain .npy array ({exc})") from exc


def _check_png_size(path: Path) -> None:
    """Refuse a PNG whose header announces more than :data:`MAX_IMAGE_PIXELS` (a decompression
    bomb) before decoding it."""
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise ValueError(f"{path}: not a PNG file")
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if width * height > MAX_IMAGE_PIXELS:
        raise ValueError(f"{path}: {width}x{height} image is larger than {MAX_IMAGE_PIXELS} pixels")


def load_depth(path: str | Path, depth_scale_m: float | None = None) -> np.ndarray:
    """Depth image in metres from a single-channel uint16 PNG/TIFF (× ``depth_scale_m``,
    default 0.001: millimetres) or a float/integer .npy (× ``depth_scale_m``, default 1)."""
    depth = _read_array(path, "depth")
    if depth.ndim != 2:
        raise ValueError(f"{path}: depth must be a single-channel image, got shape {depth.shape}")
    if depth.dtype.kind == "u" and depth.dtype.itemsize == 1:
        raise ValueError(f"{path}: 8-bit depth cannot hold metric depth; save uint16 or float")
    if depth.dtype.kind not in "uif":
        raise ValueError(f"{path}: depth must be numeric, got {depth.dtype}")
    if depth_scale_m is None:
        depth_scale_m = 1.0 if depth.dtype.kind == "f" else PNG_DEPTH_SCALE_M
    if not (_is_number(depth_scale_m) and depth_scale_m > 0):
        raise ValueError(f"depth scale must be a finite number > 0, got {depth_scale_m!r}")
    return (depth.astype(np.float64) * depth_scale_m).astype(np.float32)


def load_mask(path: str | Path, label: int | None = None) -> np.ndarray:
    """Object mask (H, W) bool: non-zero pixels, or pixels equal to ``label`` in an instance
    image. A colour PNG is refused (ambiguous)."""
    mask = _read_array(path, "mask")
    if mask.ndim != 2:
        raise ValueError(f"{path}: mask must be a single-channel image, got shape {mask.shape}")
    if mask.dtype != bool and mask.dtype.kind not in "ui":
        raise ValueError(f"{path}: mask must be bool or integer, got {mask.dtype}")
    return mask == label if label is not None else mask != 0


def parse_intrinsics(spec: str) -> tuple[np.ndarray, dict]:
    """``K`` (3, 3) from ``"fx,fy,cx,cy"`` or a JSON file holding ``"K"`` (3×3 or 9 numbers,
    row-major) or ``fx, fy, cx, cy`` (as BOP's ``camera.json``); also returns the JSON's other
    fields, those it knows checked: ``width`` and ``height`` (positive integers) and
    ``depth_scale`` (a positive number, BOP: millimetres per unit).

    Raises:
        FileNotFoundError: a ``.json`` that is not there. ValueError / TypeError: malformed
            numbers or fields, naming the file and the field.
    """
    path = Path(spec)
    if path.suffix.lower() != ".json" and not path.is_file():
        try:
            fx, fy, cx, cy = (float(x) for x in spec.split(","))
        except ValueError as exc:
            raise ValueError(f"intrinsics must be 'fx,fy,cx,cy' or a JSON file, got {spec!r}"
                             ) from exc
        return _K(fx, fy, cx, cy, spec), {}
    data = _read_json_object(path)
    for key in ("width", "height"):
        if key in data and not (_is_number(data[key]) and data[key] == int(data[key]) > 0):
            raise ValueError(f"{path}: field {key!r} must be a positive integer, got "
                             f"{data[key]!r}")
    if "depth_scale" in data and not (_is_number(data["depth_scale"]) and data["depth_scale"] > 0):
        raise ValueError(f"{path}: field 'depth_scale' must be a positive number, got "
                         f"{data['depth_scale']!r}")
    if "K" in data:
        values = data["K"]
        rows = values if isinstance(values, list) and all(isinstance(r, list) for r in values) \
            else [values]
        flat = [v for r in rows for v in r] if isinstance(values, list) else []
        if len(flat) != 9 or not all(_is_number(v) for v in flat):
            raise ValueError(f"{path}: field 'K' must hold 9 numbers (3x3 or flat, row-major), "
                             f"got {values!r}"[:300])
        return np.array(flat, dtype=np.float64).reshape(3, 3), data
    missing = [k for k in ("fx", "fy", "cx", "cy") if k not in data]
    if missing:
        raise ValueError(f"{path}: no K and missing {missing}")
    for key in ("fx", "fy", "cx", "cy"):
        if not _is_number(data[key]):
            raise ValueError(f"{path}: field {key!r} must be a number, got {data[key]!r}"[:300])
    return _K(*(float(data[k]) for k in ("fx", "fy", "cx", "cy")), str(path)), data


def _read_json_object(path: Path) -> dict:
    if not path.is_file():
        raise FileNotFoundError(f"intrinsics file not found: {path}")
    if path.stat().st_size > MAX_JSON_BYTES:
        raise ValueError(f"{path}: larger than {MAX_JSON_BYTES} bytes, not an intrinsics file")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: malformed JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object with K or fx, fy, cx, cy")
    return data


def _is_number(value: object) -> bool:
    """A finite real number (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(value)


def _K(fx: float, fy: float, cx: float, cy: float, source: str) -> np.ndarray:
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)):
        raise ValueError(f"{source}: intrinsics must be finite, got {fx}, {fy}, {cx}, {cy}")
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
