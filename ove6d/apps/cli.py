"""The ``ove6d`` command: one subcommand per job; ``ove6d COMMAND --help`` documents each.

Only the chosen command's modules are imported, so ``ove6d --help`` and ``ove6d --version``
answer without loading torch, MuJoCo or Gymnasium.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import logging
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from ove6d import __version__
from ove6d.apps.reports import write_doc
from ove6d.config import add_config_arguments, config_from_args

Handler = Callable[[argparse.Namespace], int]
EXIT_NO_ANSWER, EXIT_INPUT, EXIT_INTERNAL = 1, 2, 3


def main(argv: list[str] | None = None) -> int:
    """Run ``ove6d COMMAND [OPTIONS]``; return the exit status: 0 done, 1 no answer (no pose,
    damaged codebooks found), 2 usage or input error, 3 internal error."""
    argv = sys.argv[1:] if argv is None else list(argv)
    top = _top_parser().parse_args(argv)
    if top.command is None:
        _top_parser().print_usage(sys.stderr)
        print("ove6d: error: a command is required (ove6d --help lists them)", file=sys.stderr)
        return 2
    description, build = COMMANDS[top.command]
    parser = argparse.ArgumentParser(prog=f"ove6d {top.command}", description=description)
    handler = build(parser)
    args = parser.parse_args(top.args)
    args.command_line = " ".join(["ove6d", top.command, *top.args])
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # the library's reports
    try:
        return int(handler(args) or 0)
    except (ValueError, TypeError, OSError) as exc:  # bad input, missing or unreadable files
        print(f"ove6d {top.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except Exception:  # a defect of ours: the traceback, and an exit status of its own
        traceback.print_exc()
        print(f"ove6d {top.command}: internal error (a bug; please report it with the "
              f"traceback above)", file=sys.stderr)
        return EXIT_INTERNAL


def _top_parser() -> argparse.ArgumentParser:
    commands = "\n".join(f"  {name:15s} {text.split(';')[0].split('. ')[0]}"
                         for name, (text, _) in COMMANDS.items())
    parser = argparse.ArgumentParser(
        prog="ove6d", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="OVE6D pose estimation of unseen objects, with a MuJoCo world.",
        epilog=f"commands:\n{commands}\n\n'ove6d COMMAND --help' shows a command's options.")
    parser.add_argument("--version", action="version", version=f"ove6d {__version__}")
    parser.add_argument("command", nargs="?", choices=list(COMMANDS), metavar="COMMAND")
    parser.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return parser


# ---------------------------------------------------------------------- command parsers
def _config_parser(config: str, handler: Handler, doc: bool = False
                   ) -> Callable[[argparse.ArgumentParser], Handler]:
    """A parser builder adding the options of the config class ``"module:Class"``, imported
    only when the command runs (and ``--doc`` for commands whose tables the docs include)."""
    def build(parser: argparse.ArgumentParser) -> Handler:
        module, name = config.split(":")
        add_config_arguments(parser, getattr(importlib.import_module(module), name))
        if doc:
            parser.add_argument("--doc", default="", help="also write the tables, headed by "
                                "this command line, to this markdown file (docs/tables/ "
                                "files are included into the documentation's pages)")
        return handler
    return build


def _add_db_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db-dir", required=True, help="codebook database folder")


def _train_parser(parser: argparse.ArgumentParser) -> Handler:
    for config_cls in _train_configs():
        add_config_arguments(parser, config_cls)
    return _train


def _datagen_parser(parser: argparse.ArgumentParser) -> Handler:
    from ove6d.apps.datagen import DatagenConfig

    add_config_arguments(parser, DatagenConfig)
    for config_cls in _train_configs()[1:]:
        add_config_arguments(parser, config_cls)
    return _datagen


def _export_weights_parser(parser: argparse.ArgumentParser) -> Handler:
    parser.add_argument("--run", required=True, help="training run folder")
    parser.add_argument("--name", required=True, help="weights name, e.g. ove6d-cpu")
    parser.add_argument("--out-dir", default=None, help="destination (default: the package)")
    return _export_weights


def _codebook_parser(parser: argparse.ArgumentParser) -> Handler:
    from ove6d.devices import DEVICE_NAMES
    from ove6d.objects.library import SPLITS
    from ove6d.parallel import ParallelConfig

    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    add = actions.add_parser("add", help="build the codebooks of a mesh, a folder of meshes, a "
                                         "procedural object or a procedural pool")
    _add_db_dir(add)
    add.add_argument("--mesh", help="mesh file (OBJ/PLY/STL/GLB/OFF)")
    add.add_argument("--meshes", help="folder: every mesh file in it (ids: the file stems); "
                                      "up-to-date codebooks are kept, so a rerun resumes")
    add.add_argument("--pool", choices=SPLITS, help="a procedural split's pool "
                     "(--per-family objects a family); up-to-date codebooks are kept")
    add.add_argument("--per-family", type=int, default=1, help="--pool: objects a family")
    add.add_argument("--units", default="mm", choices=["m", "cm", "mm"], help="mesh file units")
    add.add_argument("--object-id", help="id in the database (default: file stem)")
    add.add_argument("--symmetry", default="auto",
                     help="auto (STEM.symmetry.json beside the mesh, else detected), none, or a "
                          "BOP-style JSON with symmetries_discrete/continuous (mm)")
    add.add_argument("--family", help="procedural family instead of a mesh file")
    add.add_argument("--seed", type=int, default=0, help="procedural seed")
    add.add_argument("--views", type=int, default=4000, help="codebook viewpoints N")
    add.add_argument("--weights", default=None, help="network weights (default: shipped)")
    add.add_argument("--overwrite", action="store_true", help="replace an existing codebook")
    add.add_argument("--device", default="cpu", choices=DEVICE_NAMES,
                     help="where the network encodes the views (auto: cuda when torch sees a "
                          "GPU; Ray tasks run on the CPU)")
    add_config_arguments(add, ParallelConfig)
    add.set_defaults(handler=_codebook_add)
    listing = actions.add_parser("list", help="objects in a database (and unusable entries)")
    _add_db_dir(listing)
    listing.set_defaults(handler=_codebook_list)
    check = actions.add_parser("check", help="verify every byte of codebooks (exit 1: damage)")
    _add_db_dir(check)
    check.add_argument("--object-id", default=None, help="one object (default: all)")
    check.set_defaults(handler=_codebook_check)
    remove = actions.add_parser("remove", help="delete one object's codebook")
    _add_db_dir(remove)
    remove.add_argument("--object-id", required=True, help="id to remove")
    remove.set_defaults(handler=_codebook_remove)
    return lambda args: args.handler(args)


def _segment_parser(parser: argparse.ArgumentParser) -> Handler:
    from ove6d.segmentation.depth_regions import DepthRegionConfig
    from ove6d.segmentation.instances import GroupingConfig

    _add_depth_arguments(parser)
    parser.add_argument("--weights", default=None, help="segmenter weights (default: shipped)")
    parser.add_argument("--out-file", default=None,
                        help="write the instance labels as a 16-bit PNG here (and the JSON "
                             "beside it, same stem)")
    add_config_arguments(parser, GroupingConfig)
    add_config_arguments(parser, DepthRegionConfig)
    return _segment


def _add_depth_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--depth", required=True, help="depth image: uint16 PNG or .npy")
    parser.add_argument("--depth-scale", type=float, default=None,
                        help="metres per depth unit (default: 0.001 for PNG, 1 for float .npy;"
                        " a --K JSON's depth_scale, BOP-style in mm per unit, wins)")
    parser.add_argument("--K", required=True, dest="intrinsics",
                        help="'fx,fy,cx,cy' or a JSON file with K or fx, fy, cx, cy")


def _estimate_parser(parser: argparse.ArgumentParser) -> Handler:
    from ove6d.estimator import EstimatorConfig

    _add_db_dir(parser)
    parser.add_argument("--object-id", required=True, help="object id in the database")
    _add_depth_arguments(parser)
    parser.add_argument("--mask", required=True,
                        help="mask image (PNG or .npy), non-zero = object")
    parser.add_argument("--mask-label", type=int, default=None,
                        help="use pixels equal to this value (instance label images)")
    parser.add_argument("--weights", default=None, help="network weights (default: shipped)")
    parser.add_argument("--out-file", default=None, help="also write the JSON to this file")
    add_config_arguments(parser, EstimatorConfig)
    return _estimate


def _objects_parser(parser: argparse.ArgumentParser) -> Handler:
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    listing = actions.add_parser("list", help="families, splits and metadata")
    listing.add_argument("--objects", default="test", choices=["train", "val", "test", "heldout"],
                         help="object split")
    listing.add_argument("--per-family", type=int, default=1, help="objects per family")
    listing.set_defaults(handler=_objects_list)
    export = actions.add_parser("export", help="write OBJ + PLY and metadata JSON")
    export.add_argument("--family", required=True, help="family name (see 'objects list')")
    export.add_argument("--seed", type=int, required=True, help="generator seed")
    export.add_argument("--out-dir", required=True, help="output folder")
    export.add_argument("--units", default="mm", choices=["m", "cm", "mm"], help="file units")
    export.set_defaults(handler=_objects_export)
    symmetry = actions.add_parser("symmetry", help="detect a mesh's symmetries (BOP JSON)")
    symmetry.add_argument("mesh", help="mesh file (OBJ/PLY/STL/GLB/OFF)")
    symmetry.add_argument("--units", default="mm", choices=["m", "cm", "mm"],
                          help="mesh file units")
    symmetry.add_argument("--tolerance-d", type=float, default=0.01,
                          help="largest surface distance of a symmetry / diameter")
    symmetry.set_defaults(handler=_objects_symmetry)
    return lambda args: args.handler(args)


# ---------------------------------------------------------------------- handlers
def _demo(args: argparse.Namespace) -> int:
    import numpy as np

    from ove6d.apps.demo import DemoConfig, run_demo

    config = config_from_args(DemoConfig, args)
    summary = run_demo(config)
    print(f"{'object':18s} {'symmetry':>10s} {'visible':>7s} {'status':>11s} {'ADD(-S)/d':>9s} "
          f"{'+ICP':>6s} {'rot °':>6s} {'trans mm':>8s} {'ms':>6s}")
    for o in summary["objects"]:
        errors = (f"{o['add_cascade_m'] / o['diameter_m']:9.3f} {o['add_m'] / o['diameter_m']:6.3f} "
                  f"{o['rotation_error_deg']:6.1f} {1000 * o['translation_error_m']:8.1f}"
                  if "add_m" in o else f"{'—':>9s} {'—':>6s} {'—':>6s} {'—':>8s}")
        total = o.get("timings_ms", {}).get("total", 0.0)
        print(f"{o['name']:18s} {o['symmetry']:>10s} {o['visible_fraction']:7.2f} "
              f"{o['status']:>11s} {errors} {total:6.1f}")
    estimated = [o for o in summary["objects"] if o["status"] != "not visible"]
    hits = [o.get("add_m", np.inf) < 0.1 * o["diameter_m"] for o in estimated]
    print(f"ADD(-S) < 0.1·d: {sum(hits)}/{len(estimated)} objects at least "
          f"{config.min_visible:.0%} visible (ICP: {summary['estimator']['icp']}); scene settled "
          f"in {summary['settle_steps']} physics steps")
    if config.masks == "predicted":
        right = sum(o.get("instance_correct", False) for o in estimated)
        print(f"masks predicted by the segmenter: the right instance chosen for {right}/"
              f"{len(estimated)} objects (by OVE6D's verification)")
    out = Path(config.out_dir)
    print(f"wrote {out / 'overlay.png'}, {out / 'montage.png'} and {out / 'results.json'} in "
          f"{summary['seconds']:.1f} s")
    return 0


def _train_configs() -> tuple[type, ...]:
    from ove6d.training.augment import AugmentConfig
    from ove6d.training.trainer import TrainConfig
    from ove6d.training.triplets import TripletConfig

    return TrainConfig, TripletConfig, AugmentConfig


def _train(args: argparse.Namespace) -> int:
    from ove6d.training.trainer import train

    train_cls, triplet_cls, augment_cls = _train_configs()
    out = train(config_from_args(train_cls, args), config_from_args(triplet_cls, args),
                config_from_args(augment_cls, args))
    print(f"run folder: {out}")
    return 0


def _datagen(args: argparse.Namespace) -> int:
    from ove6d.apps.datagen import DatagenConfig, generate

    _, triplet_cls, augment_cls = _train_configs()
    out = generate(config_from_args(DatagenConfig, args), config_from_args(triplet_cls, args),
                   config_from_args(augment_cls, args))
    print(f"wrote shards and dataset.json to {out}")
    return 0


def _eval_net(args: argparse.Namespace) -> int:
    from ove6d.apps.eval_net import EvalNetConfig, evaluate

    config = config_from_args(EvalNetConfig, args)
    results = evaluate(config)
    print((Path(config.out_dir) / "table.md").read_text())
    print(f"wrote {config.out_dir}/results.json in {results['seconds']:.0f} s")
    return 0


def _export_weights(args: argparse.Namespace) -> int:
    from ove6d.pretrained import WEIGHTS_DIR, export_run

    path = export_run(args.run, args.name, args.out_dir or WEIGHTS_DIR)
    print(f"wrote {path} with its .json config and training log")
    return 0


def _codebook_add(args: argparse.Namespace) -> int:
    from ove6d.codebook_db import store_codebooks
    from ove6d.parallel import ParallelConfig
    from ove6d.pretrained import DEFAULT_WEIGHTS

    sources = [name for name in ("mesh", "meshes", "family", "pool") if getattr(args, name)]
    if len(sources) != 1:
        raise ValueError("give one of --mesh, --meshes, --family or --pool")
    if args.per_family < 1:
        raise ValueError(f"--per-family must be >= 1, got {args.per_family}")
    if args.views < 1:
        raise ValueError(f"--views must be >= 1, got {args.views}")
    if args.object_id and not args.mesh:
        raise ValueError("--object-id names the object of one --mesh")
    parallel = config_from_args(ParallelConfig, args)
    if args.device != "cpu" and parallel.uses_ray:
        raise ValueError(f"--device {args.device} builds in this process: Ray tasks run on the "
                         "CPU")
    one = bool(args.mesh or args.family)
    start = time.perf_counter()
    added = store_codebooks(args.weights or DEFAULT_WEIGHTS, args.db_dir, _objects_to_add(args),
                            args.views, parallel,
                            "overwrite" if args.overwrite else "add" if one else "ensure",
                            device=args.device)
    built = [name for name, was_built in added if was_built]
    if one:
        print(f"added {added[0][0]} ({args.views} views) in {time.perf_counter() - start:.1f} "
              f"s to {args.db_dir}")
    else:
        print(f"{len(built)} codebooks built, {len(added) - len(built)} already up to date, in "
              f"{time.perf_counter() - start:.1f} s, in {args.db_dir}")
    return 0


def _objects_to_add(args: argparse.Namespace) -> list:
    """What ``codebook add`` builds: models, or functions that make them where they are built."""
    from ove6d.mesh import mesh_files
    from ove6d.objects.library import make_object, split_keys

    if args.family:
        return [functools.partial(make_object, args.family, args.seed)]
    if args.pool:  # family by family in turn: a build stopped half way covers every family
        keys = split_keys(args.pool, args.per_family)
        turns = sorted(range(len(keys)), key=lambda i: (i % args.per_family, i))
        return [functools.partial(make_object, *keys[i]) for i in turns]
    if args.mesh:
        return [functools.partial(mesh_object, args.mesh, args.units, args.symmetry,
                                  args.object_id)]
    return [functools.partial(mesh_object, str(p), args.units, args.symmetry)
            for p in mesh_files(args.meshes)]


def mesh_object(path: str, units: str, symmetry: str = "auto", object_id: str | None = None):
    """A mesh file as an :class:`~ove6d.mesh.ObjectModel` in the file's own frame (estimated
    poses come back in it), with its ``--symmetry`` (see :func:`_mesh_symmetry`)."""
    from ove6d.mesh import ObjectModel, load_object_model

    obj = load_object_model(path, units=units, name=object_id, center=False)
    return ObjectModel(obj.name, obj.mesh, _mesh_symmetry(symmetry, path, obj.mesh))


def _mesh_symmetry(choice: str, mesh_path: str, mesh):
    """``--symmetry``: auto (the file's, see ove6d.symmetry_detection), none, or a JSON file."""
    from ove6d.symmetry import Symmetry
    from ove6d.symmetry_detection import mesh_file_symmetry, read_bop_symmetry

    if choice == "auto":
        return mesh_file_symmetry(mesh_path, mesh)
    if choice == "none":
        return Symmetry.none()
    if not Path(choice).is_file():
        raise FileNotFoundError(f"--symmetry {choice}: not auto, none or a JSON file")
    return read_bop_symmetry(choice)


def _codebook_list(args: argparse.Namespace) -> int:
    from ove6d.codebook_db import CodebookDatabase

    db = CodebookDatabase(args.db_dir)
    for meta in db.list():
        print(f"{meta['object_id']:24s} {meta['views']:6d} views  diameter "
              f"{1000 * meta['diameter_m']:7.1f} mm  weights {meta['weights_id']}")
    _print_problems(db.problems())
    return 0


def _codebook_check(args: argparse.Namespace) -> int:
    from ove6d.codebook_db import CodebookDatabase

    db = CodebookDatabase(args.db_dir)
    ids = [args.object_id] if args.object_id else db.ids()
    problems = {}
    for object_id in ids:
        try:
            db.verify(object_id)
            print(f"{object_id:24s} ok")
        except (ValueError, FileNotFoundError) as exc:
            problems[object_id] = str(exc)
    _print_problems(problems)
    return EXIT_NO_ANSWER if problems else 0


def _print_problems(problems: dict[str, str]) -> None:
    for object_id, text in problems.items():
        print(f"{object_id:24s} UNUSABLE: {text} (rebuild: ove6d codebook add --overwrite; or "
              f"ove6d codebook remove)", file=sys.stderr)


def _codebook_remove(args: argparse.Namespace) -> int:
    from ove6d.codebook_db import CodebookDatabase

    CodebookDatabase(args.db_dir).remove(args.object_id)
    print(f"removed {args.object_id} from {args.db_dir}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from ove6d.apps.clutter_bench.config import BenchConfig
    from ove6d.apps.clutter_bench.report import format_summary
    from ove6d.apps.clutter_bench.run import run_bench

    config = config_from_args(BenchConfig, args)
    results = run_bench(config)
    table = format_summary(results)
    print(table)
    write_doc(args.doc, args.command_line, table)
    csv_note = ", BOP results CSVs" if config.bop_root else ""
    print(f"{results['targets']} targets in {results['seconds']:.0f} s; wrote results.json, "
          f"targets.csv{csv_note} and plots to {config.out_dir}")
    return 0


def _export_bop(args: argparse.Namespace) -> int:
    from envs.bop_export import ExportConfig, export_bop

    config = config_from_args(ExportConfig, args)
    summary = export_bop(config)
    print(f"wrote {config.scenes} scenes, {summary['objects']} models and "
          f"{summary['targets']} targets to {config.out_dir}")
    return 0


def _estimate(args: argparse.Namespace) -> int:
    from ove6d.codebook_db import CodebookDatabase
    from ove6d.estimator import EstimatorConfig, PoseEstimator
    from ove6d.inout import load_mask
    from ove6d.pretrained import DEFAULT_WEIGHTS, load_network, weights_path

    out_file = Path(args.out_file) if args.out_file else None
    if out_file is not None and (out_file.is_dir() or not out_file.parent.is_dir()):
        raise ValueError(f"--out-file {out_file}: must be a file in an existing folder")
    depth, camera = _depth_and_camera(args)
    mask = load_mask(args.mask, args.mask_label)
    network = load_network(weights_path(args.weights or DEFAULT_WEIGHTS))
    config = config_from_args(EstimatorConfig, args)
    with PoseEstimator(network, CodebookDatabase(args.db_dir), config) as estimator:
        result = estimator.estimate_one(depth, camera, args.object_id, mask)
    text = json.dumps(result.to_json(), indent=2, allow_nan=False)
    print(text)
    if out_file is not None:
        out_file.write_text(text)
    stages = ", ".join(f"{k} {v:.1f}" for k, v in result.timings_ms.items())
    print(f"{result.object_id}: {result.status}, score {result.score:.3f}; ms: {stages}",
          file=sys.stderr)
    return 0 if result.ok else EXIT_NO_ANSWER


def _depth_and_camera(args: argparse.Namespace):
    """The ``--depth`` image in metres and its camera from ``--K`` (and ``--depth-scale``)."""
    from ove6d.camera import Camera
    from ove6d.inout import load_depth, parse_intrinsics

    K, camera_info = parse_intrinsics(args.intrinsics)
    scale = args.depth_scale
    if "depth_scale" in camera_info:  # BOP: millimetres per unit
        scale = 0.001 * float(camera_info["depth_scale"])
    depth = load_depth(args.depth, scale)
    return depth, Camera.from_K(K, depth.shape[1], depth.shape[0])


def _segment(args: argparse.Namespace) -> int:
    import cv2

    from ove6d.segmentation.depth_regions import DepthRegionConfig
    from ove6d.segmentation.instances import GroupingConfig
    from ove6d.segmentation.segmenter import DEFAULT_SEGMENTER, InstanceSegmenter

    out_file = Path(args.out_file) if args.out_file else None
    if out_file is not None and (out_file.suffix.lower() != ".png" or not out_file.parent.is_dir()):
        raise ValueError(f"--out-file {out_file}: must be a .png in an existing folder")
    depth, camera = _depth_and_camera(args)
    segmenter = InstanceSegmenter(args.weights or DEFAULT_SEGMENTER,
                                  config_from_args(GroupingConfig, args),
                                  regions=config_from_args(DepthRegionConfig, args))
    result = segmenter.segment(depth, camera)
    instances = [{"label": k + 1, "score": round(float(result.scores[k]), 4),
                  "pixels": int((result.labels == k + 1).sum())} for k in range(result.count)]
    summary = {"status": result.status, "instances": instances,
               "timings_ms": {k: round(v, 2) for k, v in result.timings_ms.items()}}
    text = json.dumps(summary, indent=2)
    print(text)
    if out_file is not None:
        cv2.imwrite(str(out_file), result.labels.astype("uint16"))
        out_file.with_suffix(".json").write_text(text)
        print(f"wrote {out_file} and {out_file.with_suffix('.json')}", file=sys.stderr)
    return 0 if result.status == "ok" else EXIT_NO_ANSWER


def _seg_datagen(args: argparse.Namespace) -> int:
    from ove6d.apps.seg_datagen import SegDatagenConfig, generate

    out = generate(config_from_args(SegDatagenConfig, args))
    print(f"wrote shards and dataset.json to {out}")
    return 0


def _seg_train(args: argparse.Namespace) -> int:
    from ove6d.segmentation.training import SegTrainConfig, train

    print(f"run folder: {train(config_from_args(SegTrainConfig, args))}")
    return 0


def _seg_eval(args: argparse.Namespace) -> int:
    from ove6d.apps.seg_eval import SegEvalConfig, evaluate

    config = config_from_args(SegEvalConfig, args)
    results = evaluate(config)
    table = (Path(config.out_dir) / "table.md").read_text()
    print(table)
    write_doc(args.doc, args.command_line, table)
    print(f"wrote {config.out_dir}/results.json, table.md and pictures in "
          f"{results['seconds']:.0f} s")
    return 0


def _objects_list(args: argparse.Namespace) -> int:
    from ove6d.objects.library import make_object, split_keys

    for family, seed in split_keys(args.objects, args.per_family):
        print(json.dumps(make_object(family, seed).metadata()))
    return 0


def _objects_export(args: argparse.Namespace) -> int:
    from ove6d.mesh import export_mesh
    from ove6d.objects.library import make_object

    obj = make_object(args.family, args.seed)
    out = Path(args.out_dir)
    for suffix in (".obj", ".ply"):
        export_mesh(obj.mesh, out / f"{obj.name}{suffix}", units=args.units)
    meta = {**obj.metadata(), "units": args.units, **obj.symmetry.to_bop()}
    (out / f"{obj.name}.json").write_text(json.dumps(meta, indent=2))
    print(f"wrote {out / obj.name}.obj, .ply and .json ({args.units})")
    return 0


def _objects_symmetry(args: argparse.Namespace) -> int:
    import time

    from ove6d.mesh import load_mesh
    from ove6d.symmetry_detection import SymmetryDetectionConfig, detect_symmetry

    mesh = load_mesh(args.mesh, units=args.units, center=False)  # the file's frame
    start = time.perf_counter()
    symmetry = detect_symmetry(mesh, SymmetryDetectionConfig(tolerance_d=args.tolerance_d))
    print(json.dumps(symmetry.to_bop(), indent=2))
    print(f"{args.mesh}: {symmetry.kind} ({len(symmetry.discrete)} discrete) in "
          f"{time.perf_counter() - start:.2f} s; translations and offsets in mm, file frame",
          file=sys.stderr)
    return 0


COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], Handler]]] = {
    "demo": ("estimate poses of unseen objects in physical clutter on a MuJoCo table; the main "
             "job on embedded defaults (shipped weights, procedural objects, no downloads), "
             "see ove6d/apps/demo.py", _config_parser("ove6d.apps.demo:DemoConfig", _demo)),
    "estimate": ("pose of one object from a depth image, a mask and K (JSON out); metres, "
                 "object-to-camera, OpenCV axes, timings on stderr", _estimate_parser),
    "codebook": ("add, list or remove object codebooks", _codebook_parser),
    "objects": ("list or export procedural objects, or detect a mesh's symmetries",
                _objects_parser),
    "bench": ("the clutter stress benchmark, methods side by side; seeded clutter scenes or a "
              "BOP dataset, BOP'19 metrics per visible-fraction bin, see "
              "ove6d/apps/clutter_bench/",
              _config_parser("ove6d.apps.clutter_bench.config:BenchConfig", _bench, doc=True)),
    "export-bop": ("write seeded clutter scenes as a BOP dataset; the scenes ove6d bench draws "
                   "with the same seed, see envs/bop_export.py",
                   _config_parser("envs.bop_export:ExportConfig", _export_bop)),
    "train": ("train the OVE6D network on MuJoCo renders; resumes a run folder, see "
              "ove6d/training", _train_parser),
    "datagen": ("write training batches (object views, clutter scenes or both) as .npz shards",
                _datagen_parser),
    "eval-net": ("score network weights against baselines; viewpoint retrieval, in-plane and "
                 "verification accuracy on unseen objects, see ove6d/apps/eval_net.py",
                 _config_parser("ove6d.apps.eval_net:EvalNetConfig", _eval_net)),
    "export-weights": ("copy a training run's weights into a folder (default: the package); "
                       "an ove6d train or an ove6d seg-train run",
                       _export_weights_parser),
    "segment": ("instance masks from a depth image and K (label PNG + JSON); class-agnostic, "
                "depth only, see ove6d/segmentation", _segment_parser),
    "seg-datagen": ("write segmentation training shards from settled clutter scenes",
                    _config_parser("ove6d.apps.seg_datagen:SegDatagenConfig", _seg_datagen)),
    "seg-train": ("train the instance segmenter on seg-datagen shards; resumes a run folder",
                  _config_parser("ove6d.segmentation.training:SegTrainConfig", _seg_train)),
    "seg-eval": ("score instance masks from depth as UOIS does; the segmenter and the classical "
                 "peer on the bench's clutter frames, see ove6d/apps/seg_eval.py",
                 _config_parser("ove6d.apps.seg_eval:SegEvalConfig", _seg_eval, doc=True)),
}
"""name → (description: its first clause is the one-line help; parser builder → handler)."""


if __name__ == "__main__":
    # Run the importable module's main, not this __main__ copy: Ray tasks then pickle its
    # functions by reference (a __main__ function is pickled by value, with its globals).
    from ove6d.apps import cli

    sys.exit(cli.main())
