"""Reconstruction accuracy of `reconstruct run` on captures of reference objects, as JSON, and a picture of each
reconstruction beside its reference.

    python benchmarks/reconstruct_accuracy.py [--objects cola,handset] [--width 640 --height 480]
        [--views-per-ring 24] [--elevations 25,50] [--turned-over cola,handset] [--picture benchmarks/results/reconstruct.png]
    python benchmarks/reconstruct_objects.py --out data/rec_objects      # issue 19's objects nobody tuned for
    python benchmarks/reconstruct_accuracy.py --library data/rec_objects  # all of them, the default capture
    python benchmarks/reconstruct_accuracy.py --library data/rec_objects --realistic  # closer to real photos

The summary says which objects meet issue 19's targets (Chamfer <= 1 mm, F@2mm >= 0.90, volume error <= 5%),
what each of the others misses, the median and the worst.

Per object: `reconstruct capture` of the asset's visual mesh (seed 2) and, for the objects named by
``--turned-over``, a second capture of it upside down (seed 3, turned 35 deg, 15 mm / -10 mm off centre)
passed as `reconstruct run --turned-over`; then `reconstruct run` on the photos
(SfM, board, dense, clean, CoACD) against the watertight reference: Chamfer (mm), F-score at 2 and 5 mm,
volume error, watertightness, the whole run's wall time and each stage's; and the error of the metric scale
(the similarity from the reconstructed camera centres to the true ones: its scale minus 1, and the RMS
residual of the centres in mm). With ``--picture``, also ``<picture>_render.png``: MuJoCo renders of each
procedural asset beside its reconstruction (textured from the photos).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _picture(rows: list[tuple[str, object, object]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(4 * len(rows), 7))
    for k, (name, ref, rec) in enumerate(rows):
        for j, (mesh, title, colour) in enumerate(((ref, "reference", "0.7"), (rec, "reconstructed", "tab:red"))):
            ax = fig.add_subplot(2, len(rows), 1 + k + j * len(rows), projection="3d")
            v = mesh.vertices * 1000
            ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=mesh.faces, color=colour, linewidth=0, shade=True)
            lo, hi = ref.bounds * 1000
            c, r = (lo + hi) / 2, (hi - lo).max() / 2 + 5
            ax.set(xlim=(c[0] - r, c[0] + r), ylim=(c[1] - r, c[1] + r), zlim=(0, 2 * r), title=f"{name}: {title}")
            ax.view_init(elev=25, azim=-60)
            ax.set_box_aspect((1, 1, 1))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _renders(names: list[str], asset_dirs: list[Path], path: Path) -> None:
    """MuJoCo renders (the assets' own scene.xml): each object's procedural asset beside its reconstruction."""
    import cv2
    import mujoco
    import numpy as np

    import assets

    tiles = []
    for name, rec in zip(names, asset_dirs, strict=True):
        for scene, kind in ((assets.ROOT / name / "scene.xml", "reference"), (rec / "scene.xml", "reconstructed")):
            model = mujoco.MjModel.from_xml_path(str(scene))
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            with mujoco.Renderer(model, 320, 320) as renderer:
                cam = mujoco.MjvCamera()
                cam.lookat[:] = model.stat.center
                cam.distance, cam.elevation, cam.azimuth = 1.6 * model.stat.extent, -25.0, 120.0
                renderer.update_scene(data, cam)
                img = renderer.render().copy()
            cv2.putText(img, f"{name}: {kind}", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
            tiles.append(img)
    cv2.imwrite(str(path), cv2.cvtColor(np.hstack(tiles), cv2.COLOR_RGB2BGR))


def main() -> None:  # noqa: PLR0912, PLR0915 (a benchmark script: capture, run and score each object, one JSON)
    import numpy as np

    import assets
    from graspkit.errors import UserError
    from graspkit.meshes import load_mesh
    from reconstruct.capture import CaptureConfig, capture
    from reconstruct.pipeline import ReconstructConfig, reconstruct_asset
    from reconstruct.sfm import umeyama

    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", default="cola,handset")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--views-per-ring", type=int, default=24)
    ap.add_argument("--elevations", default="25,50")
    ap.add_argument("--turned-over", default="cola,handset", help="objects also photographed upside down ('' for none)")
    ap.add_argument("--picture", type=Path, default=None)
    ap.add_argument("--keep", type=Path, default=None, help="copy each reconstructed asset folder into KEEP/<name>")
    ap.add_argument(
        "--work",
        type=Path,
        default=None,
        help="keep the photos, assets and cameras in WORK/<name>/ (a new or empty folder) instead of a temporary one",
    )
    ap.add_argument(
        "--realistic",
        action="store_true",
        help="captures closer to real photos (CaptureConfig.realistic(): exposure, white balance, lens distortion, "
        "JPEG, a textured table and things around the board)",
    )
    ap.add_argument(
        "--library",
        type=Path,
        default=None,
        help="objects from a folder `benchmarks/reconstruct_objects.py` wrote (NAME/NAME.obj, NAME_watertight.obj, "
        "object.json) instead of the shipped assets; --objects defaults to all of them, --turned-over to none",
    )
    ap.add_argument(
        "--agree-maps",
        type=int,
        default=None,
        help="DenseConfig.agree_maps for every run (the multi-view depth check; default: the pipeline's own)",
    )
    ap.add_argument("--dense", default="", help="other DenseConfig fields for every run, e.g. contrast_sigma=15")
    ap.add_argument("--hull", default="", help="other HullConfig fields for every run, e.g. snap_radius=0.002")
    args = ap.parse_args()
    from graspkit.provenance import provenance

    # Taken now: a run lasts up to an hour, and a commit made meanwhile is not the code it runs.
    started = provenance()
    run_cfg = ReconstructConfig(name="x")
    if args.agree_maps is not None:
        run_cfg = dataclasses.replace(run_cfg, dense=dataclasses.replace(run_cfg.dense, agree_maps=args.agree_maps))
    from reconstruct.dense import with_changes

    # --dense contrast_sigma=15,contrast_floor=4 / --hull snap_radius=0.003: other fields of those configs
    for part, text in (("dense", args.dense), ("hull", args.hull)):
        try:
            changed = with_changes(getattr(run_cfg, part), text, f"--{part}")
        except UserError as exc:
            ap.error(str(exc))
        run_cfg = dataclasses.replace(run_cfg, **{part: changed})
    if args.library is not None:
        if args.objects == "cola,handset":
            args.objects = ",".join(sorted(p.name for p in args.library.iterdir() if (p / "object.json").is_file()))
        if args.turned_over == "cola,handset":
            args.turned_over = ""
    elevations = tuple(float(e) for e in args.elevations.split(","))
    out: dict = {
        "capture": {
            "width": args.width,
            "height": args.height,
            "views_per_ring": args.views_per_ring,
            "elevations_deg": elevations,
            "seed": 2,
            "realistic": args.realistic,
            "turned_over": {"objects": args.turned_over, "seed": 3, "yaw_deg": 35.0, "offset_m": [0.015, -0.01]},
        },
        "run": {
            "agree_maps": run_cfg.dense.agree_maps,
            "dense": dataclasses.asdict(run_cfg.dense),
            "hull": dataclasses.asdict(run_cfg.hull),
        },
        "objects": {},
    }
    pictures = []
    if args.work is not None:
        if args.work.exists() and any(args.work.iterdir()):
            raise SystemExit(f"--work {args.work} is not empty: give a new or empty folder")
        args.work.mkdir(parents=True, exist_ok=True)
    with contextlib.nullcontext(str(args.work)) if args.work is not None else tempfile.TemporaryDirectory() as tmp:
        for name in args.objects.split(","):
            if args.library is not None:
                folder = args.library / name
                meta = json.loads((folder / "object.json").read_text())
                visual, ref = folder / f"{name}.obj", folder / f"{name}_watertight.obj"
            else:
                meta = json.loads((assets.ROOT / name / "asset.json").read_text())
                visual = assets.ROOT / name / "meshes" / f"{name}.obj"
                ref = assets.ROOT / name / "meshes" / f"{name}_watertight.obj"
            upright = (CaptureConfig.realistic if args.realistic else CaptureConfig)(
                width=args.width,
                height=args.height,
                elevations_deg=elevations,
                views_per_ring=args.views_per_ring,
                seed=2,
            )
            cap = capture(upright, visual, Path(tmp) / name / "photos")
            turned = None
            if name in args.turned_over.split(","):
                turned = capture(
                    dataclasses.replace(upright, seed=3, turned_over=True, yaw_deg=35.0, offset=(0.015, -0.01)),
                    visual,
                    Path(tmp) / name / "photos_turned_over",
                )
            t0 = time.perf_counter()
            try:
                facts = reconstruct_asset(
                    dataclasses.replace(run_cfg, name=name, density=meta["density_kg_m3"]),
                    cap,
                    Path(tmp) / name / "asset",
                    reference=ref,
                    cameras_out=Path(tmp) / name / "cameras.json",
                    turned_over=turned,
                )
            except UserError as e:
                out["objects"][name] = {"error": str(e), "run_wall_s": round(time.perf_counter() - t0, 1)}
                print(json.dumps({name: out["objects"][name]}), flush=True)
                continue
            wall = time.perf_counter() - t0
            truth = {
                v["image"].split("/")[-1]: np.array(v["world_from_camera"])
                for v in json.loads((cap / "cameras.json").read_text())["views"]
            }
            rec = json.loads((Path(tmp) / name / "cameras.json").read_text())
            names = sorted(set(rec) & set(truth))
            src = np.array([np.array(rec[n])[:3, 3] for n in names])
            dst = np.array([truth[n][:3, 3] for n in names])
            sim = umeyama(src, dst)
            true_focal = json.loads((cap / "cameras.json").read_text())["views"][0]["K"][0][0]
            residual = np.sqrt(np.mean(np.sum((sim.apply(src) - dst) ** 2, axis=1)))
            q = facts["quality_vs_reference"]
            out["objects"][name] = {
                "chamfer_mm": q["chamfer_mm"],
                "fscore_2mm": q["fscore_2mm"],
                "fscore_5mm": q["fscore_5mm"],
                "volume_error": q["volume_error"],
                "volume_change": q["volume_change"],  # signed: + too large, - too small
                "watertight": q["watertight"],
                "metric_scale_error": round(float(sim.scale) - 1.0, 5),
                "camera_centre_rms_mm": round(1000 * float(residual), 2),
                "focal_error": round(facts["reconstruction"]["focal_px"] / true_focal - 1.0, 5),
                "registered": facts["reconstruction"]["registered"],
                "photos": facts["reconstruction"]["photos"],
                "run_wall_s": round(wall, 1),
                # The run's own stage times, and the rest of the wall time: the asset folder (CoACD's hulls, the
                # resting-pose drop, the files) and the comparison with the reference (up to 490 s of the can's 660).
                "stage_s": {
                    **facts["reconstruction"]["seconds"],
                    "asset_and_reference_s": round(wall - _staged_s(facts["reconstruction"]["seconds"]), 1),
                },
                "surface_check": facts["reconstruction"].get("surface_check"),
                "board_hull": facts["reconstruction"].get("board_hull"),
                "warnings": facts.get("warnings", []),
            }
            if turned is not None:
                side = facts["reconstruction"]["turned_over"]
                W2 = np.array(json.loads((turned / "cameras.json").read_text())["world_from_object"])
                truth = np.linalg.inv(W2)  # first board frame (the object frame) from the second
                est = np.array(side["first_from_second"])
                # Registration error: the reference's vertices placed by the estimate vs by the truth.
                v = load_mesh(ref).vertices
                v2 = v @ W2[:3, :3].T + W2[:3, 3]
                err = np.linalg.norm((v2 @ est[:3, :3].T + est[:3, 3]) - (v2 @ truth[:3, :3].T + truth[:3, 3]), axis=1)
                out["objects"][name]["turned_over"] = {
                    "photos": side["photos"],
                    "registered": side["registered"],
                    "registration_fitness": side["registration_fitness"],
                    "height_from_texture": side["height_from_texture"],
                    "registration_error_mm": {
                        "mean": round(1000 * float(err.mean()), 2),
                        "max": round(1000 * float(err.max()), 2),
                    },
                }
            print(json.dumps({name: out["objects"][name]}), flush=True)
            pictures.append((name, load_mesh(ref), load_mesh(Path(tmp) / name / "asset" / "meshes" / f"{name}.obj")))
            if args.keep is not None:
                import shutil

                kept = args.keep / name
                if kept.exists():
                    shutil.rmtree(kept)
                shutil.copytree(Path(tmp) / name / "asset", kept)
                with (kept / "README.md").open("a") as f:
                    f.write(
                        "\n## Provenance of the photos\n\n"
                        f"Made by `python benchmarks/reconstruct_accuracy.py --keep {args.keep}`: the photos are "
                        f"`reconstruct capture` renders of the procedural `{name}` asset (`python -m assets.build`), "
                        f"{len(elevations)} rings of {args.views_per_ring} views at {', '.join(f'{e:g}' for e in elevations)} "
                        f"degrees, {args.width}x{args.height}, seed 2"
                        + (", and as many of it upside down (seed 3, turned 35 degrees)" if turned is not None else "")
                        + "; the temporary folders named above are gone. The figures against the reference are "
                        "against that procedural asset's watertight mesh.\n"
                    )
        if args.picture and pictures:
            _picture(pictures, args.picture)
            if args.library is None:  # MuJoCo renders of the shipped asset beside its reconstruction
                _renders(
                    [p[0] for p in pictures],
                    [Path(tmp) / p[0] / "asset" for p in pictures],
                    args.picture.with_name(args.picture.stem + "_render.png"),
                )
    targets = {
        "chamfer_mm": ("<=", 1.0),
        "fscore_2mm": (">=", 0.95),
        "volume_error": ("<=", 0.05),
        "metric_scale_error": ("abs<=", 0.01),
        "run_wall_s": ("<=", 300),
    }
    out["targets"] = {k: f"{op} {v}" for k, (op, v) in targets.items()}
    out["summary"] = _summary(out["objects"])
    out["provenance"] = started  # the commit and tool versions this ran on
    print(json.dumps(out, indent=2))


def _staged_s(seconds: dict) -> float:
    """The wall time the run's own stage times cover: the two photo sets are registered side by side, so the
    longer set's registration counts, then the stages after it."""
    register = ("prepare_s", "board_detect_s", "sfm_s", "board_s")
    sets = [sum(seconds.get(p + k, 0.0) for k in register) for p in ("", "turned_over_")]
    after = sum(v for k, v in seconds.items() if k not in register and not k.startswith("turned_over_"))
    return max(sets) + after


# Issue 19's targets for every object with the default capture; the median F@2mm must reach 0.95.
TARGETS = {"chamfer_mm": 1.0, "fscore_2mm": 0.90, "volume_error": 0.05}
SPEED_S = 150  # issue 19 point 6: one set of 36-48 photos on 2 cores (meaningful on an idle machine only)


def _summary(objects: dict) -> dict:
    """Per object whether it meets issue 19's targets (and which figures miss), the median and the worst."""
    import numpy as np

    rows, misses = {}, {}
    for name, r in objects.items():
        if "error" in r:
            misses[name] = [f"refused: {r['error'][:160]}"]
            continue
        miss = [
            f"{k} {r[k]:.3g}"
            for k, limit in TARGETS.items()
            if r.get(k) is None or (r[k] < limit if k == "fscore_2mm" else r[k] > limit)
        ]
        rows[name] = r
        if miss:
            misses[name] = miss
    f2 = [r["fscore_2mm"] for r in rows.values()]
    worst = min(rows, key=lambda n: rows[n]["fscore_2mm"]) if rows else None
    return {
        "objects": len(objects),
        "meet_targets": sorted(set(objects) - set(misses)),
        "miss_targets": misses,
        "median_fscore_2mm": float(np.median(f2)) if f2 else None,
        "median_chamfer_mm": float(np.median([r["chamfer_mm"] for r in rows.values()])) if rows else None,
        "worst": {"object": worst, "fscore_2mm": rows[worst]["fscore_2mm"], "chamfer_mm": rows[worst]["chamfer_mm"]}
        if worst
        else None,
        "targets": {**TARGETS, "median_fscore_2mm": 0.95},
        "speed_goal_s": SPEED_S,
        # Two-set runs (--turned-over) reconstruct twice the photos: the speed goal is for one set.
        "over_speed_goal": sorted(
            n for n, r in rows.items() if "turned_over" not in r and r.get("run_wall_s", 0) > SPEED_S
        ),
    }


if __name__ == "__main__":
    main()
