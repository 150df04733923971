"""Run a benchmark into a folder: results.jsonl, summary.json, timing.json, report.html, images/.

``report.html`` stands alone (inline SVG charts, PNGs beside it): success rate per class and per clutter
level with 95% Wilson intervals, failure causes, timing, pictures of sample trials (the camera view with
the chosen grasp, the side view at the grasp and after the lift) and, for ``--suite nightly``, the trend
over the history file with a flag when the rate falls by more than the noise (two standard errors
below the mean of the earlier runs).
"""

from __future__ import annotations

import datetime as _dt
import html
import json
from pathlib import Path

import cv2
import numpy as np

from grasp_eval.benchmark import RunConfig, run_trial, summarise
from grasp_eval.planners import make_planner
from graspkit.errors import UserError
from graspkit.files import imwrite, write_text
from graspkit.provenance import atomic_output_dir, dumps, provenance, write_json

#: The nightly suite: fixed and versioned; change it only with a new version.
NIGHTLY = {
    "version": 2,  # 2: DG-BCM planners with the SOLOv2 detector beside the oracle
    "planners": ("oracle", "dgbcm-box", "dgbcm-mask"),
    "objects": ("cola", "cup", "handset", "apple", "pear"),
    "clutter": (0, 3, 6),
    "trials": 4,
    "seed": 0,
}


#: The held-out suite: the nightly's planners, objects and clutter levels, 20 trials each (300 a planner), on a
#: seed no development run or tuning choice has used. Fixed and versioned like the nightly.
HELDOUT = {
    "version": 1,
    "planners": NIGHTLY["planners"],
    "objects": NIGHTLY["objects"],
    "clutter": NIGHTLY["clutter"],
    "trials": 20,
    "seed": 104729,
}
SUITES = {"nightly": NIGHTLY, "heldout": HELDOUT}


def nightly_config(planner: str) -> RunConfig:
    """The nightly suite's RunConfig for ``planner`` (fixed objects, clutter levels, trials and seed; versioned)."""
    return suite_config("nightly", planner)


def suite_config(suite: str, planner: str) -> RunConfig:
    """The RunConfig of the fixed, versioned suite ``suite`` (a key of :data:`SUITES`) for ``planner``."""
    n = SUITES[suite]
    return RunConfig(
        planner=planner,
        objects=n["objects"],
        clutter=n["clutter"],
        trials=n["trials"],
        seed=n["seed"],
        suite=f"{suite}-v{n['version']}",
    )


def run_benchmark(
    cfg: RunConfig, out: Path, history: Path | None = None, overwrite: bool = False, progress: bool = True
) -> dict:
    """Run every trial of ``cfg`` and write the report folder ``out`` atomically. Returns the summary."""
    from tqdm import tqdm

    planner = make_planner(cfg.planner, cfg.grasp_weights, cfg.detector_weights, cfg.grasp_choice)
    planner.check_targets(cfg.objects)
    keys = cfg.trial_keys()
    picture_keys = set(keys[:: max(1, len(keys) // max(cfg.pictures, 1))][: cfg.pictures])
    with atomic_output_dir(Path(out), overwrite=overwrite) as tmp:
        (tmp / "images").mkdir()
        records, timings, shown = [], [], []
        bar = tqdm(keys, desc=f"grasp-eval {cfg.planner}", unit="trial", disable=not progress)
        for n, (target, clutter, repeat) in enumerate(bar):
            res = run_trial(cfg, planner, target, clutter, repeat, pictures=(target, clutter, repeat) in picture_keys)
            res.record["trial"] = n
            records.append(res.record)
            timings.append({"trial": n, **{k: round(v, 4) for k, v in res.timing.items()}})
            if res.pictures:
                shown.append(_save_pictures(tmp / "images", n, res))
            ok = sum(r["outcome"] == "success" for r in records)
            bar.set_postfix(success=f"{ok}/{len(records)}")
        (tmp / "results.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in records))
        write_json(tmp / "timing.json", {"trials": timings})
        summary = summarise(cfg, records, timings)
        summary["provenance"] = provenance(planner.weights, ("pin", "torch"))
        write_json(tmp / "summary.json", summary)
        write_json(tmp / "config.json", {"config": cfg, "provenance": summary["provenance"]})
        trend = []
        if history is not None and cfg.suite:
            trend = _append_history(history, cfg, summary)
        (tmp / "report.html").write_text(_html(cfg, summary, records, shown, trend))
    return summary


def _choice(summary: dict) -> str:
    """The report's sentence on how a DG-BCM planner chose its grasp (none for the oracle)."""
    if summary.get("grasp_choice") == "best":
        return " Grasp choice: the best in the target (the paper's)."
    f = summary.get("footprint")
    if not f:
        return ""
    return (
        " Grasp choice: the first of the 10 best in the target where the open gripper fits in the depth image"
        f" (a lower one in {f['not_the_best']} trials, the best turned in {f['turned']}, none fitted in {f['none_fits']})."
    )


def _save_pictures(folder: Path, n: int, res) -> dict:
    from graspkit.drawing import draw_rect

    names = {}
    cam = res.pictures["camera"].copy()
    plan = res.pictures["plan"]
    if "detection_objects" in plan.info:  # DG-BCM: what the detector found, and the chosen grasp
        from perception.overlay import draw_detections

        cam = draw_detections(cam, plan.info["detection_objects"], chosen=plan.rect)
    elif plan.rect is not None:
        draw_rect(cam, plan.rect, thickness=2)
    for key, img in (("camera", cam), ("grasp", res.pictures.get("grasp")), ("lift", res.pictures.get("lift"))):
        if img is None:
            continue
        name = f"trial{n:04d}_{key}.png"
        imwrite(folder / name, cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR))
        names[key] = f"images/{name}"
    return {"trial": n, "record": res.record, "images": names}


def _append_history(history: Path, cfg: RunConfig, summary: dict) -> list[dict]:
    """Append this run to the history file (JSON lines) and return the runs of the same suite and planner."""
    history = Path(history)
    history.parent.mkdir(parents=True, exist_ok=True)
    entry = {
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "suite": cfg.suite,
        "planner": cfg.planner,
        "success_rate": summary["success_rate"],
        "trials": summary["overall"]["trials"],
        "per_class": {k: v["success_rate"] for k, v in summary["per_class"].items()},
        "versions": {k: v for k, v in summary["provenance"]["versions"].items() if k in ("graspkit", "mujoco")},
        "commit": summary["provenance"]["commit"],
        "dirty": summary["provenance"]["dirty"],
        "weights_sha256": {k: v["sha256"] for k, v in summary["provenance"].get("weights", {}).items()},
    }
    runs = [*read_history(history), json.loads(dumps(entry))]
    with history.open("a") as f:
        f.write(dumps(entry).replace("\n", " ") + "\n")
    return [r for r in runs if r.get("suite") == cfg.suite and r.get("planner") == cfg.planner]


def read_history(history: Path) -> list[dict]:
    """The runs in a history file (JSON lines; none if it does not exist); a corrupt line is a one-line error."""
    history = Path(history)
    if not history.exists():
        return []
    if history.is_dir():
        raise UserError(f"--history {history} is a folder; give a file, e.g. {history / 'history.jsonl'}")
    runs = []
    for n, line in enumerate(history.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        if not line.strip():
            continue
        try:
            runs.append(json.loads(line))
        except json.JSONDecodeError:
            raise UserError(f"--history {history}: line {n} is not JSON; fix or move the file") from None
    return runs


def drop_flag(trend: list[dict]) -> str | None:
    """A message when the newest run's rate is more than two standard errors below the earlier mean."""
    if len(trend) < 2:
        return None
    prev = np.array([r["success_rate"] for r in trend[:-1]], float)
    p, n = float(prev.mean()), trend[-1]["trials"]
    se = np.sqrt(max(p * (1 - p), 1e-4) / max(n, 1))
    now = trend[-1]["success_rate"]
    if now < p - 2 * se:
        return (
            f"DROP: success rate {now:.3f} is below the earlier mean {p:.3f} by more than 2 standard errors ({se:.3f})"
        )
    return None


def _hand_eye_html(hand_eye) -> str:
    """The summary's hand-eye entry: a sentence for the true transform, a table for calibrated ones."""
    if not isinstance(hand_eye, dict):
        return f"<p>{html.escape(str(hand_eye))}: the simulation's own camera-to-robot transform</p>"
    rows = "".join(
        f"<tr><td>{html.escape(k.replace('_', ' '))}</td><td>{html.escape(str(v))}</td></tr>"
        for k, v in hand_eye.items()
    )
    return f"<p>estimated from board views (grasp_eval.calibration), per scene camera</p><table>{rows}</table>"


def _bars(title: str, rows: dict[str, dict]) -> str:
    """An inline SVG bar chart of success rates with their 95% intervals."""
    bar_h, gap, scale = 18, 8, 310
    # Room for the longest name on the left and "1.00 (n=1000)" on the right (about 7 px a character at 12 px).
    left = max(90, 10 + 7 * max((len(n) for n in rows), default=0))
    w = left + scale + 6 + 7 * max((len(f"1.00 (n={r['trials']})") for r in rows.values()), default=0) + 10
    h = 30 + len(rows) * (bar_h + gap)
    parts = [
        f'<svg width="{w}" height="{h}" xmlns="http://www.w3.org/2000/svg" font-size="12" font-family="sans-serif">'
    ]
    parts.append(f'<text x="0" y="14" font-weight="bold">{html.escape(title)}</text>')
    for i, (name, r) in enumerate(rows.items()):
        y = 24 + i * (bar_h + gap)
        rate = r["success_rate"] or 0.0
        lo, hi = r["ci95"]
        parts.append(f'<text x="0" y="{y + 13}">{html.escape(name)}</text>')
        parts.append(f'<rect x="{left}" y="{y}" width="{scale}" height="{bar_h}" fill="#eee"/>')
        parts.append(f'<rect x="{left}" y="{y}" width="{rate * scale:.1f}" height="{bar_h}" fill="#4a8"/>')
        parts.append(
            f'<line x1="{left + lo * scale:.1f}" x2="{left + hi * scale:.1f}" y1="{y + bar_h / 2}" y2="{y + bar_h / 2}" stroke="#222" stroke-width="2"/>'
        )
        parts.append(f'<text x="{left + scale + 6}" y="{y + 13}">{rate:.2f} (n={r["trials"]})</text>')
    parts.append("</svg>")
    return "".join(parts)


def _suite(cfg: RunConfig) -> str:
    return f"suite {html.escape(cfg.suite)}" if cfg.suite else "an ad hoc run (no suite, no trend)"


def _provenance_html(p: dict) -> str:
    """The commit (flagged when the tree was dirty), the weights' sha256 and the tool versions, as a table."""
    e = html.escape
    commit = p.get("commit") or "not a git checkout"
    if p.get("dirty"):
        commit += " (with uncommitted changes)"
    rows = [("commit", commit)]
    rows += [(f"{k} weights", f"{v['file']} sha256 {v['sha256']}") for k, v in p.get("weights", {}).items()]
    rows += [(k, v) for k, v in p.get("versions", {}).items()]
    return "<table>" + "".join(f"<tr><td>{e(str(k))}</td><td>{e(str(v))}</td></tr>" for k, v in rows) + "</table>"


def _html(cfg: RunConfig, summary: dict, records: list[dict], shown: list[dict], trend: list[dict]) -> str:
    e = html.escape
    causes = "".join(f"<tr><td>{e(k)}</td><td>{v}</td></tr>" for k, v in summary["failure_causes"].items()) or (
        "<tr><td colspan=2>none</td></tr>"
    )
    grid_head = "".join(f"<th>clutter {k}</th>" for k in cfg.clutter)
    grid = "".join(
        f"<tr><td>{e(c)}</td>"
        + "".join(
            f"<td>{r['success_rate']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] n={r['trials']}</td>"
            for r in summary["per_class_clutter"][c].values()
        )
        + "</tr>"
        for c in cfg.objects
    )
    timing = "".join(f"<tr><td>{e(k)}</td><td>{v}</td></tr>" for k, v in summary["timing_s"].items())
    pics = "".join(
        f"<figure><figcaption>trial {s['trial']}: {e(s['record']['target'])}, clutter {s['record']['clutter']}: "
        f"<b>{e(str(s['record']['outcome']))}</b></figcaption>"
        + "".join(f'<img src="{src}" alt="{k}" height="240">' for k, src in s["images"].items())
        + "</figure>"
        for s in shown
    )
    trend_html = ""
    if trend:
        flag = drop_flag(trend)
        rows = "".join(
            f"<tr><td>{e(r['date'])}</td><td>{r['success_rate']:.3f}</td><td>{r['trials']}</td></tr>"
            for r in trend[-20:]
        )
        trend_html = (
            f"<h2>Trend ({e(cfg.suite or '')})</h2>"
            + (f'<p style="color:#b00"><b>{e(flag)}</b></p>' if flag else "<p>No drop beyond noise.</p>")
            + f"<table><tr><th>date</th><th>success rate</th><th>trials</th></tr>{rows}</table>"
        )
    o = summary["overall"]
    warn = "".join(f'<p style="color:#b00"><b>Warning: {e(w)}.</b></p>' for w in summary.get("warnings", []))
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>graspkit grasp benchmark</title>
<style>body{{font-family:sans-serif;margin:2em}}td,th{{border:1px solid #ccc;padding:3px 8px}}table{{border-collapse:collapse}}
figure{{display:inline-block;margin:6px}}</style></head><body>
<h1>Grasp benchmark: planner {e(cfg.planner)}</h1>
<p>Kinova Gen3 + Robotiq 2F-85 in MuJoCo; {len(records)} trials; seed {cfg.seed}; {_suite(cfg)}.{_choice(summary)}
Success: an instance of the named class at least {cfg.execution.success_height} m above where it lay after the lift
and a {cfg.execution.hold_time} s hold. Intervals: 95% Wilson.</p>{warn}
<h2>Overall: {o["success_rate"]:.3f} [{o["ci95"][0]:.3f}, {o["ci95"][1]:.3f}] ({o["successes"]}/{o["trials"]})</h2>
{_bars("Success rate per class", summary["per_class"])}
{_bars("Success rate per clutter level (distractors)", summary["per_clutter"])}
<h2>Per class and clutter level</h2><table><tr><th>class</th>{grid_head}</tr>{grid}</table>
<h2>Failure causes</h2><table><tr><th>cause</th><th>trials</th></tr>{causes}</table>
<h2>Hand-eye transform</h2>{_hand_eye_html(summary["hand_eye"])}
<h2>Timing (seconds)</h2><table>{timing}</table>
<h2>Provenance</h2>{_provenance_html(summary.get("provenance", {}))}
{trend_html}
<h2>Sample trials</h2>{pics}
</body></html>
"""


def _rate_cell(r: dict, digits: int = 2) -> str:
    """A table cell: the rate, its 95% interval and n."""
    if r["success_rate"] is None:
        return "<td>-</td>"
    lo, hi = r["ci95"]
    return f"<td>{r['success_rate']:.{digits}f} <small>[{lo:.2f}, {hi:.2f}] n={r['trials']}</small></td>"


def write_comparison(out: Path, summaries: dict[str, dict]) -> None:
    """``out/index.html`` and ``out/comparison.json``: the planners' success rates side by side."""
    out = Path(out)
    e = html.escape
    first = next(iter(summaries.values()))
    classes, levels = list(first["per_class"]), list(first["per_clutter"])
    head = "".join(f"<th>{e(c)}</th>" for c in classes) + "".join(f"<th>clutter {e(k)}</th>" for k in levels)
    rows = ""
    for name, s in summaries.items():
        cells = "".join(_rate_cell(s["per_class"][c]) for c in classes)
        cells += "".join(_rate_cell(s["per_clutter"][k]) for k in levels)
        causes = ", ".join(f"{k} {v}" for k, v in s["failure_causes"].items()) or "none"
        p = s.get("provenance", {})
        made = (p.get("commit") or "no git")[:10] + (" dirty" if p.get("dirty") else "")
        made += "".join(f"<br>{e(k)} {v['sha256'][:12]}" for k, v in p.get("weights", {}).items())
        rows += (
            f'<tr><td><a href="{e(name)}/report.html">{e(name)}</a></td>{_rate_cell(s["overall"], 3)}{cells}'
            f"<td>{s['wrong_object_lifts']}</td><td>{e(causes)}</td><td>{made}</td></tr>"
        )
    write_text(
        out / "index.html",
        f"""<!doctype html><html><head><meta charset="utf-8"><title>graspkit planners</title>
<style>body{{font-family:sans-serif;margin:2em}}td,th{{border:1px solid #ccc;padding:3px 8px}}table{{border-collapse:collapse}}</style>
</head><body><h1>Grasp benchmark: planners side by side</h1>
<p>Success rates with their 95% Wilson intervals and trial counts.</p>
<table><tr><th>planner</th><th>overall</th>{head}<th>wrong-object lifts</th><th>failure causes</th>
<th>commit, weights sha256</th></tr>{rows}</table>
</body></html>
""",
    )
    write_json(
        out / "comparison.json",
        {
            k: {
                "success_rate": v["success_rate"],
                "per_class": v["per_class"],
                "per_clutter": v["per_clutter"],
                "failure_causes": v["failure_causes"],
                "overall": v["overall"],
                "provenance": v.get("provenance"),
            }
            for k, v in summaries.items()
        },
    )
