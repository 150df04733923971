"""Latency of SOLOv2, the grasp network and DG-BCM per frame on this CPU, as JSON.

    python benchmarks/perception_latency.py [--weights W] [--detector-weights D] [--repeats 10]

SOLOv2 (improved and original, the shipped CPU configuration): the network alone at 640x480 and
320x240 input (padded to multiples of 32), fp32 and bf16 autocast + channels_last; ``detect()`` on a
640x480 frame (what DG-BCM calls: the frame is resized to half, masks are brought back to full size);
one training step at batch 4 and 320x256 (in the precision the trainer picks on this CPU). Where the CPU has no
bf16 kernels, each bf16 row is one pass (they take seconds).

Grasp network (improved and original, channel size 32): one forward pass at 224x224 and at 320x240
(the half-scale frame DG-BCM feeds it), fp32 and bf16 autocast + channels_last. DG-BCM end to end on a
generated 640x480 frame with the shipped weights (or ``--weights``): SOLOv2, resize, grasp network,
post-processing, peak search and matching, with each network's share, in the precision DG-BCM picks on this CPU
(bf16 autocast only where the CPU has bf16 kernels: ``cpu`` and ``dgbcm_precision`` say which); with the ground truth's detections
(the grasp side alone); the networks one after the other on 2 threads, and side by side on one thread
each (``DGBCM``'s default on 2 threads).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def main() -> None:  # noqa: PLR0915 (a benchmark script: set-up, timed loops, one JSON)
    import numpy as np
    import torch

    from perception.dgbcm import DGBCM, match, solov2_detector
    from perception.grasp_net import GraspNet, GraspNetConfig
    from perception.inference import SHIPPED_DETECTOR, SHIPPED_GRASP

    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default=None)
    ap.add_argument("--detector-weights", default=None)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(2)

    from perception.inference import native_bf16

    def timed(fn, repeats: int | None = None) -> float:
        fn()
        t = []
        for _ in range(repeats or args.repeats):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
        return round(1000 * float(np.median(t)), 2)

    def forward_ms(net, shape: tuple[int, ...], prefix: str = "") -> dict:
        """Median ms of one forward pass of ``net`` on a random (1, C, H, W) input: fp32, and bf16 autocast
        with channels_last."""
        x = torch.rand(*shape)
        h, w = shape[-2:]
        res = {}
        with torch.no_grad():
            res[f"{prefix}{w}x{h}_fp32"] = timed(lambda: net(x))
            net_cl, x_cl = net.to(memory_format=torch.channels_last), x.contiguous(memory_format=torch.channels_last)
            with torch.autocast("cpu", dtype=torch.bfloat16):  # without bf16 kernels: seconds a pass, once
                res[f"{prefix}{w}x{h}_bf16_channels_last"] = timed(lambda: net_cl(x_cl), None if native_bf16() else 1)
        net.to(memory_format=torch.contiguous_format)
        return res

    # Without oneDNN's bf16 kernels (AVX2 alone) bf16 autocast is many times slower than fp32, and DG-BCM,
    # detect() and training then run in fp32 (perception.inference.resolve_bf16): the figures say which.
    cpu = {"capability": torch.backends.cpu.get_cpu_capability(), "native_bf16": native_bf16()}
    out = {
        "threads": 2,
        "cpu": cpu,
        "dgbcm_precision": "bf16" if native_bf16() else "fp32",
        "solov2_ms": {},
        "grasp_net_ms": {},
    }
    from perception.inference import detect, load_detector
    from perception.solov2 import SOLOv2, SOLOv2Config, solo_loss

    for cbam in (True, False):
        det = SOLOv2(SOLOv2Config(cbam=cbam)).eval()
        name = "improved" if cbam else "original"
        res = {"parameters": sum(p.numel() for p in det.parameters())}
        for h, w in ((480, 640), (256, 320)):
            res.update(forward_ms(det, (1, 3, h, w), "net_"))
        # Training step: a batch of 4 at 320x256 with two instances per image.
        train = SOLOv2(SOLOv2Config(cbam=cbam)).train().to(memory_format=torch.channels_last)
        opt = torch.optim.SGD(train.parameters(), lr=0.01, momentum=0.9)
        xb = torch.rand(4, 3, 256, 320).contiguous(memory_format=torch.channels_last)
        masks = [torch.zeros(2, 256, 320, dtype=torch.bool) for _ in range(4)]
        for m in masks:
            m[0, 40:120, 50:110] = True
            m[1, 130:220, 180:300] = True
        labels = [torch.tensor([0, 3]) for _ in range(4)]

        def step(train=train, opt=opt, xb=xb, masks=masks, labels=labels) -> None:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=native_bf16()):  # as the trainer picks
                outputs = train(xb)
            loss, _ = solo_loss(train, outputs, masks, labels, (256, 320))
            opt.zero_grad()
            loss.backward()
            opt.step()

        res[f"train_step_batch4_320x256_{'bf16' if native_bf16() else 'fp32'}"] = timed(step, 3)
        out["solov2_ms"][name] = res
    shipped_detector = None
    if args.detector_weights or SHIPPED_DETECTOR.exists():
        shipped_detector = load_detector(args.detector_weights or SHIPPED_DETECTOR)
    for improved in (True, False):
        net = GraspNet(GraspNetConfig(improved=improved)).eval()
        name = "improved" if improved else "original"
        res = {"parameters": sum(p.numel() for p in net.parameters())}
        for h, w in ((224, 224), (240, 320)):
            res.update(forward_ms(net, (1, 4, h, w)))
        out["grasp_net_ms"][name] = res
    from grasp_eval.planners import ground_truth_detections
    from perception.inference import load_grasp_net
    from scenegen.config import SceneConfig
    from scenegen.scene import make_scene

    scene = make_scene(SceneConfig(objects=("cola", "cup", "apple"), clutter=3, seed=0, grasp_trials=0))
    grasp_file = args.weights or (SHIPPED_GRASP if SHIPPED_GRASP.exists() else None)
    model = (
        load_grasp_net(grasp_file)
        if grasp_file
        else GraspNet(GraspNetConfig()).eval().to(memory_format=torch.channels_last)
    )
    rgb, depth = scene.frame.rgb, scene.noisy_depth
    if shipped_detector is not None:
        out["solov2_ms"]["detect_640x480_frame_shipped"] = timed(lambda: detect(shipped_detector, rgb))
    dets = ground_truth_detections(scene)
    # One after the other on 2 threads each, then side by side on one thread each (DGBCM's default on 2).
    for threads, suffix in ((1, "_one_after_the_other"), (2, "")):
        torch.set_num_threads(2)
        for rule in ("box", "mask"):
            if threads == 1:  # the grasp side alone, on 2 threads
                d = DGBCM(lambda _r: [], model, rule=rule, threads=1)
                out[f"dgbcm_{rule}_frame_ms_truth_detections"] = timed(
                    lambda d=d, rule=rule: match(dets, d.grasps(rgb, depth), "cola", rule)
                )
            if shipped_detector is None:
                continue
            full = DGBCM(solov2_detector(shipped_detector), model, rule=rule, threads=threads)
            stages: list[dict] = []  # each timed call's stage seconds (DGBCM.plan's info)

            def plan(full=full, stages=stages) -> None:
                stages.append({})
                full.plan(rgb, depth, "cola", info=stages[-1])

            out[f"dgbcm_{rule}_frame_ms{suffix}"] = timed(plan)
            out[f"dgbcm_{rule}_stages_ms{suffix}"] = {
                k: round(1000 * float(np.median([st[k] for st in stages])), 2) for k in ("detect_s", "grasp_net_s")
            }
    from graspkit.provenance import provenance

    detector = args.detector_weights or (SHIPPED_DETECTOR if SHIPPED_DETECTOR.exists() else None)
    out["provenance"] = provenance({"grasp": grasp_file, "detector": detector}, ("torch",))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
