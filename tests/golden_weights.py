"""Golden figures of the shipped weights on one fixed scene: what SOLOv2 detects and the grasp DG-BCM picks.

``python tests/golden_weights.py`` writes ``tests/golden/shipped_weights.json``; run it only when the shipped
weights change on purpose (the file records their sha256, and the test says when they differ).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

GOLDEN = Path(__file__).resolve().parent / "golden" / "shipped_weights.json"
SCENE = {"objects": ("cola", "cup", "apple"), "clutter": 2, "seed": 4, "grasp_trials": 0, "grasp_turned_trials": 0}
TARGETS = ("cola", "cup", "apple")
MIN_SCORE = 0.5


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def figures(threads: int = 2) -> dict:
    """Detections above MIN_SCORE and DG-BCM's chosen grasp (box and mask rules) for each target; ``threads``
    as DGBCM takes it (2: the networks side by side, 1: one after the other)."""
    import cv2
    import torch

    from perception.dgbcm import DGBCM, solov2_detector
    from perception.inference import SHIPPED, detect, load_detector, load_grasp_net
    from scenegen.config import SceneConfig
    from scenegen.scene import make_scene

    torch.manual_seed(0)
    torch.set_num_threads(2)
    scene = make_scene(SceneConfig(**SCENE))
    rgb, depth = scene.frame.rgb, scene.frame.depth
    detector = load_detector(SHIPPED["detector"])
    grasp_net = load_grasp_net(SHIPPED["grasp"])
    dets = [
        {"label": label, "score": round(float(score), 4), "box": [round(float(v), 2) for v in box]}
        for label, score, box, _ in detect(detector, rgb)
        if score >= MIN_SCORE
    ]
    plans = {}
    for rule in ("box", "mask"):
        planner = DGBCM(solov2_detector(detector), grasp_net, rule=rule, threads=threads)
        for target in TARGETS:
            m = planner.plan(rgb, depth, target)
            g = m.grasp
            plans[f"{rule}:{target}"] = (
                {"cause": m.cause}
                if g is None
                else {
                    "x": round(g.x, 2),
                    "y": round(g.y, 2),
                    "angle": round(g.angle, 4),
                    "quality": round(m.quality, 4),
                }
            )
    # The grasp network's angle map (the frame at the network's scale): where a peak moved by a pixel or two,
    # the test reads the angle at the golden pixel (on a can seen from above every angle holds: the map varies there).
    from perception.grasp_data import normalise_input
    from perception.inference import predict_maps

    h, w = depth.shape
    sh, sw = (round(h * planner.scale) // 4) * 4, (round(w * planner.scale) // 4) * 4
    small = normalise_input(
        cv2.resize(rgb, (sw, sh), interpolation=cv2.INTER_AREA),
        cv2.resize(depth, (sw, sh), interpolation=cv2.INTER_NEAREST),
    )
    _, angle_map, _ = predict_maps(grasp_net, small, planner.bf16)
    return {
        "scene": {k: list(v) if isinstance(v, tuple) else v for k, v in SCENE.items()},
        "weights_sha256": {k: sha256(SHIPPED[k]) for k in ("detector", "grasp")},
        "detections": dets,
        "plans": plans,
        "angle_map": (angle_map, w / sw),  # not in the golden file: (map, frame pixels per map pixel)
    }


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps({k: v for k, v in figures().items() if k != "angle_map"}, indent=1) + "\n")
    print(f"wrote {GOLDEN}")
