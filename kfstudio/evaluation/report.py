"""The report's files: results.json, report.md (tables) and PNG plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io import write_text_atomic

FORMAT, FORMAT_VERSION = "kfstudio-eval", 1
PLOTS = ("tracking_pck.png", "tracking_joints.png", "drift.png", "recognition.png")
MAIN_METHODS = ("kfstudio full", "kfstudio full, true region", "shape context full",
                "open loop (previous frame)", "Lucas-Kanade", "key-frame copy")


def write_report(out: Path, results: dict) -> list[Path]:
    """Write results.json, report.md and the plots into ``out``; the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "results.json", json.dumps(results, indent=1, default=_json))
    written = [out / "results.json"]
    written += write_plots(out, results)
    write_text_atomic(out / "report.md", markdown(results, [p.name for p in written[1:]]))
    return [*written, out / "report.md"]


def _json(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON: {type(v).__name__}")


def _f(v, digits: int = 3) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(r) + " |" for r in rows), ""]


def tracking_tables(tracking: dict) -> list[str]:
    lines = []
    for case, fig in tracking.items():
        if "skipped" in fig:
            lines += [f"### {case}", "", f"Skipped: {fig['skipped']}", ""]
            continue
        ref = "OpenPose reference (an estimator, not ground truth)" \
            if fig["reference"] == "estimator" else "exact rendered joints"
        held = "tuned on" if fig.get("tuned_on") else "held out (not tuned on)"
        lines += [f"### {case}", "", f"{fig['frames']} of {fig['n_frames']} frames scored "
                  f"against {ref}; key frames: {fig['keyframes']}; {held}.", ""]
        region, conf = fig.get("region"), fig.get("confidence")
        if region:
            lines += [f"kfstudio's region: IoU with the true region {_f(region['iou_mean'])} "
                      f"on average, >= 0.7 on {_f(region['iou_share_07'])} of the frames; "
                      f"{region['empty_frames']} frames without edge points; sources "
                      + ", ".join(f"{k} {v}" for k, v in region["sources"].items()) + ".", ""]
        if conf and conf.get("spearman") is not None:
            lines += [f"Rank correlation of kfstudio default's joint confidence with its "
                      f"error: {_f(conf['spearman'])} (negative: confidence predicts "
                      "accuracy).", ""]
        rows = [[m, _f(r["pck10_upper"]), _f(r["pck20_upper"]), _f(r["pck10_lower"]),
                 _f(r["pck20_lower"]), _f(r["mean_error_upper"], 1),
                 _f(r["mean_error_lower"], 1), _f(r["ms_per_frame"], 0)]
                for m, r in fig["methods"].items()]
        lines += _table(["method", "PCK@0.1 upper", "PCK@0.2 upper", "PCK@0.1 lower",
                         "PCK@0.2 lower", "mean px upper", "mean px lower", "ms/frame"], rows)
        joints = list(next(iter(fig["methods"].values()))["error_per_joint"])
        rows = [[m, *(_f(r["error_per_joint"][j], 1) for j in joints)]
                for m, r in fig["methods"].items()]
        lines += ["Mean pixel error per joint:", "", *_table(["method", *joints], rows)]
    return lines


def region_tables(regions: dict) -> list[str]:
    """The region of interest on panned real Weizmann frames."""
    w = regions.get("weizmann", {})
    if not w or "skipped" in w:
        return [f"Skipped: {w.get('skipped', 'not run')}", ""]
    rows = [[seq, setting, _f(r.get("iou_mean")), _f(r.get("iou_share_07")),
             str(r.get("frames", r.get("failed", "")))]
            for seq, settings in w.items() for setting, r in settings.items()]
    return ["Weizmann frames (real pixels, fixed camera) through the virtual camera; true "
            "region from the silhouette's box (for jumping jacks the box grows with the "
            "arms, so the torso-anchored truth is rough):", "",
            *_table(["sequence", "setting", "IoU mean", "IoU >= 0.7", "frames"], rows)]


def recognition_tables(recognition: dict) -> list[str]:
    lines = []
    tennis = recognition.get("tennis", {})
    if tennis:
        lines += ["### Strokes in rendered tennis (forehand_start or forehand_contact, +/- 3 "
                  "frames)", "",
                  "The \"penn strokes\" sequences play real strokes of other players (Penn "
                  "Action forehands among serves) and are recognised with key frames from "
                  "another player's stroke. Penn's start label is each clip's first frame, an "
                  "arbitrary phase; the rows \"..., contact\" find the stroke's contact instead "
                  "(the striking wrist's speed peak in Penn's joints, a label that means the "
                  "same for every player) with key frames at the key player's contact. The "
                  "oracle row is no method: the same aligned rule on the distances of the "
                  "exact joints to the key frames' joints (pose only); where it misses too, the "
                  "key frames' stroke and the labelled events disagree whatever the matcher.",
                  ""]
        rows = []
        for case, fig in tennis.items():
            for m, r in fig["methods"].items():
                other = r.get("on_other_events", {})
                rows.append([case, m, _f(r["precision"], 2), _f(r["recall"], 2),
                             _f(r["f1"], 2), f"{r['hits']}/{r['found']}/{r['truth']}",
                             ", ".join(f"{k} {v['fired']}/{v['events']}"
                                       for k, v in other.items()) or "-",
                             _f(r["ms_per_frame"], 0)])
        lines += _table(["sequence", "method", "P", "R", "F1", "hits/found/true",
                         "fired on other events", "ms/frame"], rows)
        several = [(case, r) for case, fig in tennis.items()
                   for m, r in fig["methods"].items() if r.get("other_strokes")]
        if several:
            lines += ["The row \"with backhand + serve libraries\" detects the case's stroke "
                      "beside a backhand and a serve library (upper-body key frames from one "
                      "render of another seed) and merges the three into one labelled event "
                      "list, as `kfstudio detect --library A --library B ...` does (where two "
                      "strokes fire within half a stroke, the better score keeps the frame). "
                      "The other strokes' own figures in that list:", ""]
            rows = [[case, stroke, _f(o["precision"], 2), _f(o["recall"], 2), _f(o["f1"], 2),
                     f"{o['hits']}/{o['found']}/{o['truth']}"]
                    for case, r in several for stroke, o in r["other_strokes"].items()]
            lines += _table(["sequence", "stroke", "P", "R", "F1", "hits/found/true"], rows)
    golf = recognition.get("golf", {})
    if golf:
        lines += ["### Golf events on rendered Penn golfers (+/- 4 frames)", "",
                  "Real swing motion of other golfers (Penn Action) rendered with a club, "
                  "recognised with another golfer's key frames: the top of the backswing by "
                  "the top key frame's distance curve (`kfstudio detect`) and by the movement "
                  "from its pose towards the impact key frame's (`detect --by motion`: its "
                  "onset), the impact at that movement's end (`--at end`).", ""]
        rows = [[case, m, _f(r["precision"], 2), _f(r["recall"], 2), _f(r["f1"], 2),
                 f"{r['hits']}/{r['found']}/{r['truth']}"]
                for case, fig in golf.items() for m, r in fig["methods"].items()]
        lines += _table(["sequence", "event, found by", "P", "R", "F1", "hits/found/true"],
                        rows)
    frames = recognition.get("weizmann_frames", {})
    lines += ["### Weizmann, real frames (cycle or step starts, +/- 3 frames)", ""]
    if "skipped" in frames:
        lines += [f"Skipped: {frames['skipped']}", ""]
    elif frames:
        rows = [[case, m, _f(r["precision"], 2), _f(r["recall"], 2), _f(r["f1"], 2),
                 f"{r['hits']}/{r['found']}/{r['truth']}", _f(r["ms_per_frame"], 0)]
                for case, fig in frames.items() for m, r in fig["methods"].items()]
        lines += _table(["sequence", "matcher", "P", "R", "F1", "hits/found/true",
                         "ms/frame"], rows)
    sil = recognition.get("weizmann_silhouettes", {})
    lines += ["### Weizmann, silhouettes of every actor, key frames from one actor", ""]
    if "skipped" in sil:
        lines += [f"Skipped: {sil['skipped']}", ""]
    elif sil:
        rows = [[action, f"{fig['key_actor']} -> {len(fig['per_actor'])} actors", m,
                 _f(r["precision"], 2), _f(r["recall"], 2), _f(r["f1"], 2),
                 f"{r['hits']}/{r['found']}/{r['truth']}", _f(r["ms_per_frame"], 0)]
                for action, fig in sil.items() for m, r in fig["pooled"].items()]
        lines += _table(["action", "key frames", "matcher", "P", "R", "F1",
                         "hits/found/true", "ms/frame"], rows)
    return lines


def markdown(results: dict, plots: list[str]) -> str:
    run = results["run"]
    lines = [
        "# kfstudio accuracy report", "",
        f"`kfstudio eval{' --quick' if run['mode'] == 'quick' else ''}` "
        f"(kfstudio {run['version']}), {run['date']}, {run['seconds'] / 60:.1f} min on "
        f"{run['cpus']} CPU cores, {run['workers']} matcher workers. Seeds are fixed; a second "
        "run gives the same figures (the times vary).", "",
        "PCK@a: share of joints within a x max(width, height) of the reference person box. "
        "Times are wall time per frame of the whole video, matching included (the pipeline "
        "methods use the process pool, the open-loop baselines one process; the template "
        "localisation is cached after the first method, kfstudio transfer, and counts in its "
        "time only).", "",
        "## Methods", "",
        *(f"- **{m}**: {h}" for m, h in results["methods"].items()), "",
        "## Tracking", "", *tracking_tables(results["tracking"]),
        "## Region of interest on real pixels with camera motion", "",
        *region_tables(results.get("regions", {})),
        "## Recognition", "", *recognition_tables(results["recognition"]),
        "## Plots", "", *(f"![{p}]({p})" for p in plots), "",
    ]
    if results.get("skipped"):
        lines += ["## Skipped", "", *(f"- {k}: {v}" for k, v in results["skipped"].items()),
                  ""]
    return "\n".join(lines)


# -- plots ---------------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _scored(tracking: dict) -> dict:
    return {c: f for c, f in tracking.items() if "methods" in f}


def write_plots(out: Path, results: dict) -> list[Path]:
    plt = _pyplot()
    tracking = _scored(results["tracking"])
    paths = []
    for name, draw in (("tracking_pck.png", _plot_pck), ("tracking_joints.png", _plot_joints),
                       ("drift.png", _plot_drift), ("recognition.png", _plot_recognition)):
        fig = draw(plt, tracking, results["recognition"])
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        paths.append(out / name)
    return paths


def _plot_pck(plt, tracking, _recognition):
    cases = list(tracking)
    methods = list(dict.fromkeys(m for f in tracking.values() for m in f["methods"]))
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
    width = 0.8 / max(len(methods), 1)
    for ax, half in zip(axes, ("upper", "lower"), strict=True):
        for i, m in enumerate(methods):
            vals = [tracking[c]["methods"].get(m, {}).get(f"pck20_{half}", np.nan)
                    for c in cases]
            ax.bar(np.arange(len(cases)) + i * width, vals, width, label=m)
        ax.set_xticks(np.arange(len(cases)) + 0.4 - width / 2, cases, rotation=20)
        ax.set_title(f"PCK@0.2, {half} body")
        ax.set_ylim(0, 1)
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    return fig


def _plot_joints(plt, tracking, _recognition):
    cases = list(tracking)
    fig, axes = plt.subplots(len(cases) or 1, 1, figsize=(11, 2.6 * max(len(cases), 1)),
                             squeeze=False)
    for ax, case in zip(axes[:, 0], cases, strict=False):
        rows = tracking[case]["methods"]
        for m in MAIN_METHODS:
            if m in rows:
                per = rows[m]["error_per_joint"]
                ax.plot(list(per), [np.nan if v is None else v for v in per.values()], "o-",
                        label=m, ms=3)
        ax.set_title(f"{case}: mean px error per joint", fontsize=9)
        ax.set_yscale("log")
        ax.tick_params(axis="x", labelsize=7)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=3)
    fig.tight_layout()
    return fig


def _plot_drift(plt, tracking, _recognition):
    fig, ax = plt.subplots(figsize=(11, 3.8))
    case = "sample" if "sample" in tracking else next(iter(tracking), None)
    if case:
        fig_c = tracking[case]
        frames = np.asarray(fig_c["scored_frames"])
        for m in MAIN_METHODS:
            if m in fig_c["methods"]:
                e = np.array([np.nan if v is None else v
                              for v in fig_c["methods"][m]["error_over_time"]])
                ax.plot(frames, e, label=m, lw=1)
        ax.set_title(f"{case}: mean upper-body error per frame (px): open loop drifts, "
                     "the closed loop does not")
        ax.set_yscale("log")
        ax.set_xlabel("frame")
        ax.legend(fontsize=7, ncol=3)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _plot_recognition(plt, _tracking, recognition):
    bars = []  # (label, method, f1)
    for case, fig in recognition.get("tennis", {}).items():
        bars += [(case, m, r["f1"]) for m, r in fig["methods"].items()]
    for case, fig in recognition.get("weizmann_frames", {}).items():
        if isinstance(fig, dict) and "methods" in fig:
            bars += [(f"W {case}", m, r["f1"]) for m, r in fig["methods"].items()]
    for action, fig in recognition.get("weizmann_silhouettes", {}).items():
        if isinstance(fig, dict) and "pooled" in fig:
            bars += [(f"W silhouettes {action}", m, r["f1"]) for m, r in fig["pooled"].items()]
    cases = list(dict.fromkeys(b[0] for b in bars))
    methods = list(dict.fromkeys(b[1] for b in bars))
    fig, ax = plt.subplots(figsize=(12, 4.2))
    width = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        vals = {c: f for c, mm, f in bars if mm == m}
        ax.bar(np.arange(len(cases)) + i * width, [vals.get(c, np.nan) for c in cases], width,
               label=m)
    ax.set_xticks(np.arange(len(cases)) + 0.4 - width / 2, cases, rotation=25, fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_title("start detection F1 (+/- 3 frames)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig
