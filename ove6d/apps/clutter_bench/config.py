"""The clutter benchmark's settings (``ove6d bench``)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal, get_args

from envs.scene import ClutterLevel, SceneConfig, clutter_config
from envs.sensor import DepthNoiseLevel
from ove6d.cache import resolve_codebook_dir
from ove6d.config import check_fields
from ove6d.devices import DeviceName
from ove6d.estimator import EstimatorConfig
from ove6d.identification import IdentifyConfig
from ove6d.objects.library import SPLITS, per_family_for
from ove6d.parallel import ParallelConfig
from ove6d.pretrained import DEFAULT_WEIGHTS
from ove6d.segmentation.segmenter import DEFAULT_SEGMENTER

Method = Literal["ove6d", "ove6d+icp", "histogram", "histogram+icp", "fpfh+ransac+icp",
                 "ppf+icp", "centroid+icp"]
METHODS: tuple[str, ...] = get_args(Method)
"""OVE6D without and with ICP; the same cascade with the non-learned histogram retrieval; the
classic depth-only peers (FPFH + RANSAC, point-pair features); the centroid with the identity
rotation + ICP."""
PEERS = ("fpfh+ransac+icp", "ppf+icp", "centroid+icp")
"""The methods that are not OVE6D's cascade."""
Identity = Literal["verify", "overlap"]
PREDICTED_MASKS = "predicted"


@dataclass(frozen=True)
class BenchConfig:
    out_dir: str = field(default="outputs/bench", metadata={"help": "output folder"})
    db_dir: str = field(default="", metadata={
        "help": "codebook database (default: the user cache, one folder per N)"})
    weights: str = field(default=DEFAULT_WEIGHTS, metadata={"help": "shipped name or file"})
    objects: str = field(default="test", metadata={
        "help": "test, heldout, or a folder of mesh files (see --units)"})
    units: Literal["m", "cm", "mm"] = field(default="mm", metadata={
        "help": "units of the mesh files in a folder"})
    clutter: ClutterLevel = field(default="light", metadata={
        "help": "clutter preset of the simulated scenes (envs.scene.CLUTTER_PRESETS)"})
    per_family: int = field(default=0, metadata={
        "help": "procedural objects per family (0: 2, or enough for the preset's scenes)"})
    scenes: int = field(default=50, metadata={"help": "clutter scenes"})
    objects_min: int = field(default=0, metadata={
        "help": "fewest objects per scene (0: the preset's)"})
    objects_max: int = field(default=0, metadata={
        "help": "most objects per scene (0: the preset's)"})
    min_visible: float = field(default=0.1, metadata={"help": "targets are at least this visible"})
    depth_noise: DepthNoiseLevel = field(default="none", metadata={"help": "depth noise level"})
    masks: str = field(default="gt", metadata={
        "help": "gt, mild, moderate or severe (the true visible masks, degraded); predicted "
                "(the segmenter's instances, see --identity); with --bop-root also mask_visib "
                "(= gt) or a folder of masks laid out like the split (SCENE/IM_GT.png)"})
    identity: Identity = field(default="verify", metadata={
        "help": "with --masks predicted, which instance is the target: chosen by OVE6D's "
                "verification (ove6d.identification), or the one overlapping the true mask "
                "most (isolates mask quality)"})
    segmenter: str = field(default=DEFAULT_SEGMENTER, metadata={
        "help": "with --masks predicted: segmenter weights, shipped name or file"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints N"})
    device: DeviceName = field(default="cpu", metadata={
        "help": "where the network runs (codebooks, estimates): cpu, cuda, or auto (cuda when "
                "torch sees a GPU); Ray tasks run on the CPU"})
    methods: tuple[Method, ...] = field(default=METHODS, metadata={"help": "methods to run"})
    overlays: int = field(default=3, metadata={"help": "frames drawn with poses"})
    seed: int = field(default=0, metadata={"help": "seed of scenes, noise and masks"})
    bop_root: str = field(default="", metadata={
        "help": "evaluate on a BOP dataset in this folder instead of simulated scenes"})
    bop_split: str = field(default="test", metadata={"help": "BOP split folder"})
    bop_models: str = field(default="models", metadata={
        "help": "BOP models folder under the root (T-LESS: models_cad)"})
    bop_camera: str = field(default="camera.json", metadata={
        "help": "BOP camera file under the root (T-LESS: camera_primesense.json)"})
    targets: str = field(default="", metadata={
        "help": "BOP targets JSON (default: ROOT/test_targets_bop19.json, else all instances)"})
    images: int = field(default=0, metadata={"help": "BOP: the first N images only (0 = all)"})
    quick: bool = field(default=False, metadata={
        "help": "smoke preset: 3 scenes of 4-6 objects, 500-view codebooks, 1 object a family"})
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig, metadata={
        "hide": ("icp", "retrieval")})  # the methods set these
    """OVE6D's cascade settings (icp and retrieval follow the method)."""
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)
    """How ``--identity verify`` ranks and tries instances."""
    parallel: ParallelConfig = field(default_factory=ParallelConfig)
    """Where codebooks are built and frames scored (here, or Ray tasks)."""

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("scenes", "views"):
            if getattr(self, name) < 1:
                raise ValueError(f"BenchConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("per_family", "objects_min", "objects_max"):
            if getattr(self, name) < 0:
                raise ValueError(f"BenchConfig.{name} must be >= 0, got {getattr(self, name)}")
        self.scene_config()  # objects_min <= objects_max
        if not self.methods:
            raise ValueError("BenchConfig.methods is empty")
        if self.device != "cpu" and self.parallel.uses_ray:
            raise ValueError(f"--device {self.device} runs in this process: Ray tasks "
                             "(--ray-workers, --ray-address) run the network on the CPU")
        if self.predicted_masks and self.identity == "verify" and \
                not any(m not in PEERS for m in self.methods):
            raise ValueError("--masks predicted --identity verify identifies instances with an "
                             "OVE6D method: add one to --methods, or use --identity overlap")

    @property
    def predicted_masks(self) -> bool:
        """The targets' masks come from the segmenter."""
        return self.masks == PREDICTED_MASKS

    def resolved(self) -> BenchConfig:
        """The config with the quick preset applied and the codebook folder named (the user
        cache's for its N when ``db_dir`` is empty)."""
        config = self if not self.quick else replace(
            self, scenes=min(self.scenes, 3), objects_min=4, objects_max=6, views=500,
            per_family=self.per_family or 1, quick=False)
        return replace(config, db_dir=resolve_codebook_dir(config.db_dir, config.views))

    def scene_config(self, pool_size: int | None = None) -> SceneConfig:
        """The clutter preset with the configured object counts (capped at the pool's)."""
        return clutter_config(self.clutter, self.objects_min, self.objects_max, pool_size)

    def pool_per_family(self) -> int:
        """Objects per family of a procedural pool: as set, or enough for the scenes."""
        split = self.objects if self.objects in SPLITS else "test"
        return per_family_for(split, self.scene_config().objects_max, self.per_family)

    def method_estimator(self, method: str) -> EstimatorConfig:
        """The cascade settings of one of OVE6D's methods (ICP and retrieval from its name)."""
        return replace(self.estimator, icp="after" if method.endswith("+icp") else "off",
                       retrieval="histogram" if method.startswith("histogram") else "learned")
