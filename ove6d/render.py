"""MuJoCo offscreen renderer of meshes at given object-to-camera poses.

Convention: poses are ``R_obj2cam`` (3, 3) and ``t_obj2cam_m`` (3,) in the OpenCV camera frame
(x right, y down, z forward), metres. Depth is z-depth in metres, float32, 0 where no surface.
Labels are int32, 0 for background and ``i + 1`` for mesh ``i``.

The world frame of the internal MuJoCo model *is* the OpenCV camera frame: a fixed MuJoCo camera
sits at the origin with its axes turned so that it looks along +z with image-down along +y, and
every mesh hangs on a mocap body whose world pose is its object-to-camera pose; meshes not
drawn in a frame are switched off through their geom group, so one renderer can hold many. Intrinsics are
written into the model before each render, so one renderer serves any :class:`Camera` whose
image fits the offscreen buffer. A renderer holds one GL context, whatever the image sizes it
is asked for: on Mesa's llvmpipe a context held ~17 MB of native memory, ~11 MB more for a
960×720 offscreen buffer and 64 MB more for MuJoCo's default shadow map (which depth and
segmentation passes never draw, :func:`measurement_renderer`). A renderer is not thread-safe
(a GL context belongs to one thread).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from ove6d.camera import Camera, mujoco_camera_intrinsics, mujoco_camera_rotation
from ove6d.gl import select_headless_gl
from ove6d.transforms import as_rotation_matrices, quat_wxyz_from_matrix

select_headless_gl()
import mujoco  # noqa: E402  (MuJoCo reads MUJOCO_GL on import)

_HIDDEN_GROUP = 5  # meshes not drawn this frame sit in this geom group, switched off


@dataclass(frozen=True)
class Rendering:
    """One rendered frame.

    Attributes:
        depth_m: (H, W) float32 z-depth in metres, 0 = no surface.
        labels: (H, W) int32, 0 = background, ``i + 1`` = mesh ``i`` (visible pixels).
    """

    depth_m: np.ndarray
    labels: np.ndarray

    def mask(self, index: int) -> np.ndarray:
        """Visible mask (H, W) bool of mesh ``index``."""
        return self.labels == index + 1


class MeshRenderer:
    """Render a fixed set of meshes at any poses through any pinhole camera.

    Args:
        meshes: triangle meshes (vertices in metres, in the object frame).
        max_width, max_height: largest image the renderer will be asked for (offscreen buffer).
    """

    def __init__(self, meshes: Sequence[trimesh.Trimesh], max_width: int = 640,
                 max_height: int = 480) -> None:
        if len(meshes) == 0:
            raise ValueError("MeshRenderer needs at least one mesh")
        self.max_width, self.max_height = int(max_width), int(max_height)
        self.model = _build_model(meshes, self.max_width, self.max_height)
        self.data = mujoco.MjData(self.model)
        self.num_meshes = len(meshes)
        self._geom_ids = np.array([self.model.geom(f"mesh{i}").id for i in range(len(meshes))])
        self._geom_to_label = np.zeros(self.model.ngeom + 1, dtype=np.int32)
        self._geom_to_label[self._geom_ids] = np.arange(1, len(meshes) + 1)
        self._renderer: SizedRenderer | None = None  # one GL context for every image size
        self._option = mujoco.MjvOption()
        self._option.geomgroup[_HIDDEN_GROUP] = 0

    def render(self, camera: Camera, R_obj2cam: np.ndarray, t_obj2cam_m: np.ndarray,
               indices: Sequence[int] | None = None) -> Rendering:
        """Render meshes ``indices`` (default: all, in order) at the given poses.

        Args:
            camera: intrinsics, image size and clipping range.
            R_obj2cam: (M, 3, 3) rotations, one per rendered mesh.
            t_obj2cam_m: (M, 3) translations in metres.
            indices: which meshes the M poses belong to; the others are not drawn.

        Returns:
            :class:`Rendering` with depth and visible-instance labels.
        """
        indices = list(range(self.num_meshes)) if indices is None else [int(i) for i in indices]
        R, t = _check_poses(R_obj2cam, t_obj2cam_m, len(indices))
        self._place(indices, t, quat_wxyz_from_matrix(R))
        renderer = self._prepare(camera)
        depth = self._depth(renderer, camera)
        renderer.enable_segmentation_rendering()
        renderer.update_scene(self.data, camera=0, scene_option=self._option)
        geom_ids = renderer.render()[..., 0]
        renderer.disable_segmentation_rendering()
        labels = self._geom_to_label[np.where(geom_ids < 0, self.model.ngeom, geom_ids)]
        depth[labels == 0] = 0.0
        return Rendering(depth_m=depth, labels=labels)

    def render_depth_batch(self, camera: Camera, R_obj2cam: np.ndarray, t_obj2cam_m: np.ndarray,
                           index: int = 0) -> np.ndarray:
        """Depth images (B, H, W) float32 of mesh ``index`` alone at B poses.

        The codebook and training workhorse: one GL context, one depth pass per pose, the
        per-frame set-up (context, render flags, which mesh is drawn) and the conversion to
        metres done once for the batch (the same images as one :meth:`render` at a time).

        Args:
            R_obj2cam: (B, 3, 3) rotations.
            t_obj2cam_m: (B, 3) translations, or (3,) shared by all poses.
        """
        R, t = _check_poses(R_obj2cam, t_obj2cam_m)
        renderer = self._prepare(camera)
        self._show([index])
        quats = quat_wxyz_from_matrix(R)

        def place(b: int) -> None:
            self._move([index], t[b : b + 1], quats[b : b + 1])

        return renderer.depth_images(self.data, self._option, 0, camera, place, len(R))

    def render_depth_each(self, cameras: Sequence[Camera], R_obj2cam: np.ndarray,
                          t_obj2cam_m: np.ndarray, indices: Sequence[int]) -> list[np.ndarray]:
        """Depth images of B meshes, each alone, at its own pose through its own camera: a list
        of B (H_b, W_b) float32 images (a scene's unoccluded silhouettes, each in a small
        window of the image, in one call).

        Args:
            cameras: B cameras (image sizes may differ).
            R_obj2cam: (B, 3, 3) rotations; t_obj2cam_m: (B, 3) translations.
            indices: B mesh indices.
        """
        if len(cameras) != len(indices):
            raise ValueError(f"expected one camera per mesh, got {len(cameras)} cameras and "
                             f"{len(indices)} meshes")
        R, t = _check_poses(R_obj2cam, t_obj2cam_m, len(indices))
        quats = quat_wxyz_from_matrix(R)
        out = []
        for b, (camera, index) in enumerate(zip(cameras, indices)):
            renderer = self._prepare(camera)
            self._place([int(index)], t[b : b + 1], quats[b : b + 1])
            out.append(self._depth(renderer, camera))
        return out

    def close(self) -> None:
        """Free the GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> MeshRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _place(self, indices: list[int], t: np.ndarray, quat_wxyz: np.ndarray) -> None:
        self._show(indices)
        self._move(indices, t, quat_wxyz)

    def _show(self, indices: list[int]) -> None:
        """Draw meshes ``indices`` only."""
        for i in indices:
            if not 0 <= i < self.num_meshes:
                raise ValueError(f"mesh index {i} out of range for {self.num_meshes} meshes")
        self.model.geom_group[self._geom_ids] = _HIDDEN_GROUP
        self.model.geom_group[self._geom_ids[indices]] = 0

    def _move(self, indices: list[int], t: np.ndarray, quat_wxyz: np.ndarray) -> None:
        self.data.mocap_pos[indices] = t
        self.data.mocap_quat[indices] = quat_wxyz
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def _prepare(self, camera: Camera) -> SizedRenderer:
        if camera.width > self.max_width or camera.height > self.max_height:
            raise ValueError(
                f"camera image {camera.width}x{camera.height} exceeds this renderer's buffer "
                f"{self.max_width}x{self.max_height}; create MeshRenderer(max_width=..., "
                "max_height=...) large enough")
        configure_camera(self.model, 0, camera)
        if self._renderer is None:
            self._renderer = measurement_renderer(self.model, camera.height, camera.width)
        self._renderer.resize(camera.height, camera.width)
        return self._renderer

    def _depth(self, renderer: SizedRenderer, camera: Camera) -> np.ndarray:
        return render_depth(renderer, self.data, camera, 0, self._option)


class SizedRenderer(mujoco.Renderer):
    """A ``mujoco.Renderer`` whose image size can change (any size up to the model's offscreen
    buffer): MuJoCo draws into and reads from the buffer's lower-left ``width`` × ``height``
    rectangle, so one GL context serves every size. It sets the three attributes
    ``mujoco.Renderer`` keeps the size in (tested against fresh renderers of each size)."""

    def resize(self, height: int, width: int) -> None:
        """Render ``height`` × ``width`` images from now on (pixels)."""
        buffer = self._model.vis.global_
        if not (1 <= width <= buffer.offwidth and 1 <= height <= buffer.offheight):
            raise ValueError(f"image {width}x{height} does not fit the offscreen buffer "
                             f"{buffer.offwidth}x{buffer.offheight}")
        self._width, self._height = int(width), int(height)
        self._rect = mujoco.MjrRect(0, 0, self._width, self._height)

    def depth_images(self, data: mujoco.MjData, option: mujoco.MjvOption, camera_id: int,
                     camera: Camera, place: Callable[[int], None], count: int) -> np.ndarray:
        """``count`` z-depth images (count, H, W) float32 in metres from MuJoCo camera
        ``camera_id`` (configured with :func:`configure_camera` for ``camera``), 0 where
        nothing was hit; ``place(b)`` poses ``data`` for image ``b``. What
        :func:`render_depth` makes of each frame (the same conversion, the same pixels), with
        the context made current, the render flags set and the MuJoCo camera built once."""
        if self._mjr_context is None:
            raise RuntimeError("depth_images cannot be called after close")
        if self._gl_context:
            self._gl_context.make_current()
        view = mujoco.MjvCamera()
        view.type, view.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, camera_id
        flags = self._scene.flags.copy()
        raw = np.empty((count, self._height, self._width), np.float32)
        try:
            for b in range(count):
                place(b)
                mujoco.mjv_updateScene(self._model, data, option, None, view,
                                       mujoco.mjtCatBit.mjCAT_ALL, self._scene)
                self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
                self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
                mujoco.mjr_render(self._rect, self._scene, self._mjr_context)
                mujoco.mjr_readPixels(None, raw[b], self._rect, self._mjr_context)
        finally:
            self._scene.flags[:] = flags
        depth = _metric_depth(raw[:, ::-1] if self._gl_context else raw, camera)
        depth[depth >= camera.zfar_m * (1 - 1e-4)] = 0.0  # the far plane is "no surface"
        return depth


def measurement_renderer(model: mujoco.MjModel, height: int, width: int) -> SizedRenderer:
    """A ``mujoco.Renderer`` (:class:`SizedRenderer`) for depth and segmentation passes: its
    offscreen buffer has no multisampling and its context no shadow map. Those passes read the
    very same pixels either way (tested; they draw no lighting), Mesa's llvmpipe draws a
    single-sample buffer about a third faster, and the shadow map (``shadowsize`` 4096: a
    64 MB texture) is native memory every context would hold for nothing; colour images keep
    the model's ``offsamples`` and ``shadowsize``."""
    quality = model.vis.quality
    samples, shadow = quality.offsamples, quality.shadowsize
    quality.offsamples = quality.shadowsize = 0  # read when the GL context is made
    try:
        return SizedRenderer(model, height, width)
    finally:
        quality.offsamples, quality.shadowsize = samples, shadow


def configure_camera(model: mujoco.MjModel, camera_id: int, camera: Camera) -> None:
    """Write ``camera``'s intrinsics and clipping range into MuJoCo camera ``camera_id``
    (metres: the model's ``statistic.extent`` must be 1)."""
    attrs = mujoco_camera_intrinsics(camera)
    model.cam_resolution[camera_id] = attrs["resolution"]
    model.cam_sensorsize[camera_id] = attrs["sensorsize"]
    model.cam_intrinsic[camera_id] = (*attrs["focal"], *attrs["principal"])
    model.vis.map.znear = camera.znear_m
    model.vis.map.zfar = camera.zfar_m


def render_depth(renderer: SizedRenderer, data: mujoco.MjData, camera: Camera, camera_id: int,
                 option: mujoco.MjvOption) -> np.ndarray:
    """z-depth (H, W) float32 in metres from MuJoCo camera ``camera_id`` (configured with
    :func:`configure_camera`), 0 where nothing was hit (the far plane)."""
    return renderer.depth_images(data, option, camera_id, camera, lambda b: None, 1)[0]


def _metric_depth(window_depth: np.ndarray, camera: Camera) -> np.ndarray:
    """Metres (float32) from MuJoCo's reversed-Z window depth: the conversion
    ``mujoco.Renderer`` applies (its float32 projection terms, float64 arithmetic), so that
    batched and single renders agree to the bit."""
    zfar, znear = np.float32(camera.zfar_m), np.float32(camera.znear_m)
    c_coef = -(zfar + znear) / (zfar - znear)
    d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
    c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
    d_coef = np.float32(-0.5) * d_coef
    return (d_coef / (window_depth.astype(np.float64) + c_coef)).astype(np.float32)


def _check_poses(R: np.ndarray, t: np.ndarray, count: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Validated (N, 3, 3) rotations and (N, 3) translations; N is ``count`` or, when None, the
    number of rotations, a single (3,) translation then being shared by all."""
    R = as_rotation_matrices(R, "R_obj2cam").reshape(-1, 3, 3)
    count = len(R) if count is None else count
    t = np.asarray(t, dtype=np.float64)
    t = np.broadcast_to(t, (count, 3)) if t.shape == (3,) else t.reshape(-1, 3)
    if len(R) != count or len(t) != count:
        raise ValueError(f"expected {count} poses, got {len(R)} rotations and {len(t)} translations")
    if not np.all(np.isfinite(t)):
        raise ValueError("t_obj2cam_m contains NaN or inf")
    return R, t


def _build_model(meshes: Sequence[trimesh.Trimesh], max_width: int,
                 max_height: int) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.modelname = "ove6d_mesh_renderer"
    spec.visual.global_.offwidth = max_width
    spec.visual.global_.offheight = max_height
    spec.stat.extent = 1.0
    spec.stat.center = [0.0, 0.0, 0.0]
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    camera = spec.worldbody.add_camera(name="cam")
    camera.pos = [0.0, 0.0, 0.0]
    camera.quat = quat_wxyz_from_matrix(mujoco_camera_rotation(np.eye(3)))
    camera.sensor_size = [1.0, 1.0]  # overwritten per render; non-zero selects intrinsics mode
    camera.intrinsic = [1.0, 1.0, 0.0, 0.0]
    for i, mesh in enumerate(meshes):
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int32)
        if len(faces) == 0 or not np.all(np.isfinite(vertices)):
            raise ValueError(f"mesh {i} has no faces or non-finite vertices")
        asset = spec.add_mesh(name=f"asset{i}")
        asset.uservert = vertices.ravel().tolist()
        asset.userface = faces.ravel().tolist()
        asset.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # open meshes render too
        body = spec.worldbody.add_body(name=f"body{i}", mocap=True)
        body.add_geom(name=f"mesh{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"asset{i}",
                      contype=0, conaffinity=0, rgba=palette_rgba(i))
    return spec.compile()


def palette_rgba(i: int) -> list[float]:
    hue = (i * 0.618034) % 1.0
    r, g, b = (0.5 + 0.4 * np.cos(2 * np.pi * (hue + k / 3)) for k in range(3))
    return [float(r), float(g), float(b), 1.0]
