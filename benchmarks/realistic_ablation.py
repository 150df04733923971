"""Which part of the realistic capture costs a reconstruction its accuracy: each part on its own.

    python benchmarks/realistic_ablation.py --library data/rec_objects --object box_fine_texture --work DIR
        [--variants default,realistic,exposure_only,...] [--seed 2] [--dense contrast_sigma=5,...]

The object (a folder that ``benchmarks/reconstruct_objects.py`` wrote) is photographed once per variant and
reconstructed with the capture's known poses, so that only the surface stages count (stereo, silhouettes,
carving). Prints JSON: F@2mm, Chamfer, volume error, the surface check and the warnings of each variant.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path


def variants(seed: int) -> dict:
    """Variant name -> CaptureConfig: the default, the realistic, and each realistic part alone."""
    from reconstruct.capture import CaptureConfig

    real = CaptureConfig.realistic
    return {
        "default": CaptureConfig(seed=seed),
        "realistic": real(seed=seed),
        "scene_only": real(seed=seed, exposure=(1.0, 1.0), white_balance=0.0, radial_k1=0.0, jpeg_quality=0),
        "photometric_only": real(seed=seed, clutter=0, table_texture=False),
        "exposure_only": CaptureConfig(seed=seed, exposure=real().exposure),
        "white_balance_only": CaptureConfig(seed=seed, white_balance=real().white_balance),
        "distortion_only": CaptureConfig(seed=seed, radial_k1=real().radial_k1),
        "jpeg_only": CaptureConfig(seed=seed, jpeg_quality=real().jpeg_quality),
    }


def main(argv: list[str] | None = None) -> int:
    from graspkit.errors import UserError
    from graspkit.provenance import provenance
    from reconstruct.capture import capture
    from reconstruct.dense import with_changes
    from reconstruct.pipeline import ReconstructConfig, reconstruct_asset

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--library", type=Path, required=True)
    p.add_argument("--object", required=True)
    p.add_argument("--work", type=Path, required=True, help="a new or empty folder for the photos and assets")
    p.add_argument("--variants", default=None, help="comma-separated (default: all)")
    p.add_argument("--seed", type=int, default=2)
    p.add_argument("--dense", default="", help="DenseConfig fields to change, e.g. contrast_sigma=5,contrast_floor=4")
    args = p.parse_args(argv)
    table = variants(args.seed)
    chosen = args.variants.split(",") if args.variants else list(table)
    unknown = sorted(set(chosen) - set(table))
    if unknown:
        p.error(f"unknown variants {', '.join(unknown)}; known: {', '.join(table)}")
    if args.work.exists() and any(args.work.iterdir()):
        p.error(f"--work {args.work} is not empty")
    folder = args.library / args.object
    if not (folder / "object.json").is_file():
        p.error(f"{folder} is not an object of a library (no object.json); see benchmarks/reconstruct_objects.py")
    meta = json.loads((folder / "object.json").read_text())
    out = {"provenance": provenance(), "object": args.object, "seed": args.seed, "variants": {}}
    cfg = ReconstructConfig(name=args.object, density=meta["density_kg_m3"])
    if args.dense:
        try:
            cfg = dataclasses.replace(cfg, dense=with_changes(cfg.dense, args.dense))
        except UserError as exc:
            p.error(str(exc))
    out["dense"] = dataclasses.asdict(cfg.dense)
    for name in chosen:
        photos = capture(table[name], folder / f"{args.object}.obj", args.work / name / "photos")
        t0 = time.perf_counter()
        facts = reconstruct_asset(
            cfg,
            photos,
            args.work / name / "asset",
            reference=folder / f"{args.object}_watertight.obj",
            known_poses=photos / "cameras.json",
        )
        q = facts["quality_vs_reference"]
        out["variants"][name] = {
            "fscore_2mm": q["fscore_2mm"],
            "chamfer_mm": q["chamfer_mm"],
            "volume_error": q["volume_error"],
            "surface_check": facts["reconstruction"]["surface_check"],
            "warnings": facts.get("warnings", []),
            "run_wall_s": round(time.perf_counter() - t0, 1),
        }
        print(json.dumps({name: out["variants"][name]}), flush=True)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
