"""Latency of the grasp network and of DG-BCM per frame on this CPU, as JSON.

    python benchmarks/perception_latency.py [--weights W] [--repeats 10]

Grasp network (improved and original, channel size 32): one forward pass at 224x224 and at 320x240
(the half-scale frame DG-BCM feeds it), fp32 and bf16 autocast + channels_last; DG-BCM end to end on a
generated 640x480 frame: resize, grasp network, post-processing, peak search and matching (detections
from the ground truth: the detector's own cost is the SOLOv2 issue's).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def main() -> None:
    import numpy as np
    import torch

    from perception.dgbcm import DGBCM, match
    from perception.grasp_net import GraspNet, GraspNetConfig

    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default=None)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(2)

    def timed(fn) -> float:
        fn()
        t = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
        return round(1000 * float(np.median(t)), 2)

    out = {"threads": 2, "grasp_net_ms": {}}
    for improved in (True, False):
        net = GraspNet(GraspNetConfig(improved=improved)).eval()
        name = "improved" if improved else "original"
        res = {"parameters": sum(p.numel() for p in net.parameters())}
        for h, w in ((224, 224), (240, 320)):
            x = torch.randn(1, 4, h, w)
            with torch.no_grad():
                res[f"{w}x{h}_fp32"] = timed(lambda: net(x))  # noqa: B023
                net_cl, x_cl = (
                    net.to(memory_format=torch.channels_last),
                    x.contiguous(memory_format=torch.channels_last),
                )
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    res[f"{w}x{h}_bf16_channels_last"] = timed(lambda: net_cl(x_cl))  # noqa: B023
                net = net.to(memory_format=torch.contiguous_format)
        out["grasp_net_ms"][name] = res
    from grasp_eval.planners import ground_truth_detections
    from perception.train_grasp import load_weights
    from scenegen.config import SceneConfig
    from scenegen.scene import make_scene

    scene = make_scene(SceneConfig(objects=("cola", "cup", "apple"), clutter=3, seed=0, grasp_trials=0))
    model = (
        load_weights(args.weights)
        if args.weights
        else GraspNet(GraspNetConfig()).eval().to(memory_format=torch.channels_last)
    )
    for rule in ("box", "mask"):
        d = DGBCM(lambda _r: [], model, rule=rule)
        dets = ground_truth_detections(scene)
        out[f"dgbcm_{rule}_frame_ms"] = timed(
            lambda d=d, dets=dets, rule=rule: match(dets, d.grasps(scene.frame.rgb, scene.noisy_depth), "cola", rule)
        )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
