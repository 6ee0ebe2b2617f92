"""Reading the inputs of a pose query from files: depth images, masks and intrinsics.

Convention: depth comes back as float32 z-depth in metres (0 = no reading); masks as bool.
Nothing here executes code from a file (``np.load(allow_pickle=False)``, JSON, PNG).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

PNG_DEPTH_SCALE_M = 0.001  # the usual uint16 depth PNG stores millimetres


def _read_array(path: str | Path, what: str) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    if path.suffix.lower() == ".npy":
        try:
            return np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise ValueError(f"{path}: not a plain .npy array ({exc})") from exc
    if path.suffix.lower() in (".png", ".tif", ".tiff"):
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"{path}: unreadable image")
        return image
    raise ValueError(f"{path}: {what} must be .png, .tif or .npy")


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
    if not depth_scale_m > 0:
        raise ValueError(f"depth scale must be > 0, got {depth_scale_m}")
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
    fields (e.g. ``width``, ``height``, ``depth_scale``)."""
    path = Path(spec)
    if path.suffix.lower() == ".json" or path.is_file():
        if not path.is_file():
            raise FileNotFoundError(f"intrinsics file not found: {path}")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: malformed JSON ({exc})") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a JSON object with K or fx, fy, cx, cy")
        if "K" in data:
            K = np.asarray(data["K"], dtype=np.float64)
            if K.size != 9:
                raise ValueError(f"{path}: K must hold 9 numbers, got {K.size}")
            return K.reshape(3, 3), data
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in data]
        if missing:
            raise ValueError(f"{path}: no K and missing {missing}")
        fx, fy, cx, cy = (float(data[k]) for k in ("fx", "fy", "cx", "cy"))
    else:
        try:
            fx, fy, cx, cy = (float(x) for x in spec.split(","))
        except ValueError as exc:
            raise ValueError(f"intrinsics must be 'fx,fy,cx,cy' or a JSON file, got {spec!r}"
                             ) from exc
        data = {}
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), data
