"""Rendering evaluation results: a markdown report, the JSON, and PNG plots (matplotlib, Agg backend).

Input is the dict of ``adafuse.eval.evaluate.run_evaluation``; nothing here computes a metric.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from adafuse.io.atomic import write_text_atomic
from adafuse.engine import METHODS as _METHODS

LABELS = {m.name: m.label for m in _METHODS.values()}

GOAL_RATIO = 0.35  # AdaFuse MPJPE <= 0.35 x NoFuse
GOAL_PCKH_OCCLUDED = 0.90
SWEEP_TOLERANCE_MM = 0.5  # "does not grow as cameras are added", allowing this much noise per step



def _weight_rule(rule: str | None) -> str:
    """The report's line naming the view-weight rule of its DLTs (``EngineConfig.view_weights``)."""
    text = {"usable": "`usable`, the paper's rule: weight 1 for a view whose fused heatmap maximum is above the "
                      "threshold, else 0",
            "confidence": "`confidence`: each view weighted by its fused heatmap maximum"}
    return (f"View weights of the DLTs (adafuse.engine, `view_weights`): {text.get(rule, f'`{rule}`')} (NoFuse + "
            "weighted DLT always uses `confidence`; AdaFuse's learned weights act in the fusion, before the DLT).")

def _fmt(x: Any, nd: int = 1, pct: bool = False) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{100 * x:.{nd}f}" if pct else f"{x:.{nd}f}"


def goals(results: dict) -> dict:
    """The issue's goals, checked on the results: each {met: bool|None, value, target, note}."""
    m = results.get("methods", {})
    out: dict[str, Any] = {}
    mp = {k: v.get("mpjpe_mm") for k, v in m.items() if v.get("mpjpe_mm") is not None}
    if "adafuse" in mp:
        best = min(mp, key=mp.get)
        out["adafuse_lowest_mpjpe"] = {"met": best == "adafuse", "value": mp["adafuse"], "best": best,
                                       "best_mm": mp[best]}
    if "adafuse" in mp and "nofuse" in mp and mp["nofuse"]:
        r = mp["adafuse"] / mp["nofuse"]
        out["adafuse_vs_nofuse_ratio"] = {"met": r <= GOAL_RATIO, "value": r, "target": GOAL_RATIO}
    if "adafuse" in m and m["adafuse"].get("pckh_occluded") is not None:
        v = m["adafuse"]["pckh_occluded"]
        out["adafuse_pckh_occluded"] = {"met": v >= GOAL_PCKH_OCCLUDED, "value": v, "target": GOAL_PCKH_OCCLUDED}
    sw = results.get("camera_sweep") or {}
    seq = [x for x in (sw.get("mpjpe_mm", {}).get("adafuse") or []) if x is not None]
    if len(seq) >= 2:
        worst = max(b - a for a, b in zip(seq, seq[1:]))
        out["adafuse_no_growth_with_cameras"] = {"met": worst <= SWEEP_TOLERANCE_MM, "largest_increase_mm": worst,
                                                 "tolerance_mm": SWEEP_TOLERANCE_MM}
    return out


def shown_path(path: Any) -> Any:
    """A path as written in the report: relative to the working directory when inside it (portable docs)."""
    if not isinstance(path, str) or not Path(path).is_absolute():
        return path
    try:
        return str(Path(path).relative_to(Path.cwd()))
    except ValueError:
        return path


def markdown(results: dict, plots: dict[str, str] | None = None) -> str:
    """The report as markdown text."""
    plots = plots or {}
    s = results.get("settings", {})
    L: list[str] = ["# AdaFuse evaluation", ""]
    if s.get("backbone") == "gt-noisy":
        L += ["> **Backbone: `gt-noisy` pseudo-backbone** (Gaussian heatmaps at the true projections, occluded joints",
              "> displaced/weakened). NOT a trained network: these figures test the machinery, not the paper's claims.", ""]
    L += [f"Data `{shown_path(s.get('data'))}` split `{s.get('split')}`, {s.get('frames')} frames, {s.get('views')} views, "
          f"{s.get('joints')} joints; backbone `{shown_path(s.get('backbone'))}`; RANSAC threshold {s.get('ransac_threshold_px')} px; "
          f"PCKh@{s.get('pckh_t')} with head length {100 * (s.get('pckh_head_fraction') or 0):.1f}% of the box width.", "",
          f"MPJPE: {s.get('mpjpe')}.", "", _weight_rule(s.get("view_weights")), ""]
    m = results.get("methods", {})
    L += ["## Methods", "",
          "| method | MPJPE (mm) | MPJPE common joints (mm) | official masked-as-zero (mm) | valid joints | PCKh all | PCKh occluded |",
          "|---|---|---|---|---|---|---|"]
    for k, v in m.items():
        L.append(f"| {LABELS.get(k, k)} | {_fmt(v.get('mpjpe_mm'))} | {_fmt(v.get('mpjpe_common_mm'))} | "
                 f"{_fmt(v.get('mpjpe_masked_as_zero_mm'))} | {_fmt(v.get('valid_fraction'), 1, True)}% | "
                 f"{_fmt(v.get('pckh_all'), 1, True)}% | {_fmt(v.get('pckh_occluded'), 1, True)}% |")
    L.append("")
    if m:
        first = next(iter(m.values()))
        ts = first.get("pckh_curve", {}).get("t", [])
        if ts:
            L += ["PCKh at other thresholds (head = 2.5% of the box width is a few pixels on small persons, so "
                  "PCKh@0.5 asks for sub-heatmap-cell accuracy):", "",
                  "| method | " + " | ".join(f"all @{t:g}" for t in ts) + " | " + " | ".join(f"occluded @{t:g}" for t in ts)
                  + " | median 2D error (head lengths), all / occluded |",
                  "|---|" + "---|" * (2 * len(ts) + 1)]
            for k, v in m.items():
                c = v.get("pckh_curve", {})
                med = v.get("median_2d_error_head_lengths", {})
                L.append(f"| {LABELS.get(k, k)} | " + " | ".join(f"{_fmt(x, 1, True)}%" for x in c.get("all", []))
                         + " | " + " | ".join(f"{_fmt(x, 1, True)}%" for x in c.get("occluded", []))
                         + f" | {_fmt(med.get('all'), 2)} / {_fmt(med.get('occluded'), 2)} |")
            L.append("")
    if "nofuse_weighted" in m:
        L += ["NoFuse + weighted DLT (not in the paper) triangulates NoFuse's 2D joints with each view weighted by its "
              "heatmap maximum: a fusion-free baseline stronger than the paper's NoFuse; its 2D joints (and PCKh) are "
              "NoFuse's. The goals compare AdaFuse with the paper's NoFuse.", ""]
    if "ransac" in m:
        L += ["RANSAC changes only the triangulation; its 2D joints (and PCKh) are NoFuse's."]
        sel = s.get("ransac_selection") or {}
        if sel.get("grid_px"):
            L += [f"Its inlier threshold ({sel['threshold_px']:g} px) was picked from {sel['grid_px']} px as the one with "
                  f"the lowest RANSAC MPJPE ({', '.join(_fmt(x) for x in sel['mpjpe_mm'])} mm) on the first evaluated "
                  "frames, which favours RANSAC."]
        L.append("")
    if "mpjpe" in plots:
        L += [f"![MPJPE per method]({plots['mpjpe']})", ""]
    g = goals(results)
    if g:
        L += ["## Goals", "", "| goal | met | value |", "|---|---|---|"]
        for k, v in g.items():
            val = {kk: vv for kk, vv in v.items() if kk != "met"}
            L.append(f"| {k} | {'yes' if v['met'] else 'NO'} | {json.dumps(val)} |")
        L.append("")
    if m:
        names = list(next(iter(m.values())).get("mpjpe_per_joint_mm", {}))
        L += ["## MPJPE per joint (mm)", "", "| joint | " + " | ".join(LABELS.get(k, k) for k in m) + " |",
              "|---|" + "---|" * len(m)]
        for j in names:
            L.append(f"| {j} | " + " | ".join(_fmt(v["mpjpe_per_joint_mm"].get(j)) for v in m.values()) + " |")
        L.append("")
        first = next(iter(m.values()))["by_occluded_views"]
        L += ["## MPJPE by number of occluded views (mm; paper Table 9)", "",
              "| occluded views | share of joints | " + " | ".join(LABELS.get(k, k) for k in m) + " |",
              "|---|---|" + "---|" * len(m)]
        for i, c in enumerate(first["views"]):
            if not first["share"][i]:
                continue
            L.append(f"| {c} | {_fmt(first['share'][i], 1, True)}% | "
                     + " | ".join(_fmt(v["by_occluded_views"]["mpjpe_mm"][i]) for v in m.values()) + " |")
        L.append("")
        if "occluded" in plots:
            L += [f"![MPJPE by occluded views]({plots['occluded']})", ""]
    eg = results.get("error_groups")
    if eg:
        L += ["## MPJPE in six groups of NoFuse's per-frame error (mm; paper Fig. 12)", "",
              "| group (NoFuse mm) | frames | " + " | ".join(LABELS.get(k, k) for k in eg["mpjpe_mm"]) + " |",
              "|---|---|" + "---|" * len(eg["mpjpe_mm"])]
        for i, n in enumerate(eg["frames"]):
            lo, hi = eg["edges_mm"][i], eg["edges_mm"][i + 1]
            L.append(f"| {_fmt(lo)}-{_fmt(hi)} | {n} | " + " | ".join(_fmt(v[i]) for v in eg["mpjpe_mm"].values()) + " |")
        L.append("")
        if "groups" in plots:
            L += [f"![Error groups]({plots['groups']})", ""]
    sw = results.get("camera_sweep")
    if sw:
        L += ["## MPJPE against the number of cameras (mm)", "",
              f"Nested subsets of views in the order {sw['order']} (each next camera the farthest from those chosen).", "",
              "| cameras | " + " | ".join(LABELS.get(k, k) for k in sw["mpjpe_mm"]) + " |",
              "|---|" + "---|" * len(sw["mpjpe_mm"])]
        for i, k in enumerate(sw["views"]):
            L.append(f"| {k} | " + " | ".join(_fmt(v[i]) for v in sw["mpjpe_mm"].values()) + " |")
        L.append("")
        if "sweep" in plots:
            L += [f"![Camera sweep]({plots['sweep']})", ""]
    ab = results.get("ablation")
    if ab:
        L += ["## Ablation of the weight network inputs (AdaFuse)", "", "| weight net | MPJPE (mm) | PCKh occluded |",
              "|---|---|---|"]
        for k, v in ab.items():
            L.append(f"| {k} | {_fmt(v['mpjpe_mm']) if v else 'not run'} | "
                     f"{(_fmt(v['pckh_occluded'], 1, True) + '%') if v else '-'} |")
        L.append("")
    ge = results.get("generalisation")
    if ge:
        L += ["## Generalisation to other rigs (mm; paper Table 7)", "",
              "The same backbone on every rig; only the weight net differs (the paper also retrains the backbone per "
              "dataset).", "",
              "| rig | views | frames | NoFuse | ScoreFuse | AdaFuse, net of the main rig | AdaFuse, net trained on this rig |",
              "|---|---|---|---|---|---|---|"]
        for k, v in ge.items():
            L.append(f"| {k} | {v['views']} | {v['frames']} | {_fmt(v['nofuse_mm'])} | {_fmt(v['scorefuse_mm'])} | "
                     f"{_fmt(v['adafuse_transferred_mm'])} | {_fmt(v['adafuse_trained_here_mm'])} |")
        L.append("")
    we = results.get("weight_examples")
    if we:
        w = m.get("adafuse", {}).get("weights", {})
        L += ["## Learned weights (paper Fig. 9)", "",
              f"Mean AdaFuse weight over all frames: visible joints {_fmt(w.get('mean_visible'), 3)}, "
              f"occluded joints {_fmt(w.get('mean_occluded'), 3)}.", ""]
        if "weights" in plots:
            L += [f"![Learned weights]({plots['weights']})", ""]
    return "\n".join(L) + "\n"


def plot_all(results: dict, out_dir: Path) -> dict[str, str]:
    """PNG plots into ``out_dir``; returns name -> file name (relative)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    made: dict[str, str] = {}

    def save(fig, name: str, key: str) -> None:
        tmp = out_dir / f".{name}.tmp.png"
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
        plt.close(fig)
        tmp.replace(out_dir / name)
        made[key] = name

    m = results.get("methods", {})
    if m:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        names = list(m)
        vals = [m[k]["mpjpe_mm"] or 0 for k in names]
        ax.bar([LABELS.get(k, k) for k in names], vals, color="C0")
        for i, v in enumerate(vals):
            ax.text(i, v, f"{v:.1f}", ha="center", va="bottom", fontsize=8)
        ax.set_ylabel("MPJPE (mm)")
        ax.set_title("3D error per method")
        save(fig, "mpjpe_methods.png", "mpjpe")

        fig, ax = plt.subplots(figsize=(6, 3.5))
        for k, v in m.items():
            b = v["by_occluded_views"]
            xs = [c for c, sh in zip(b["views"], b["share"]) if sh]
            ys = [y for y, sh in zip(b["mpjpe_mm"], b["share"]) if sh]
            ax.plot(xs, [float("nan") if y is None else y for y in ys], marker="o", label=LABELS.get(k, k))
        ax.set_xlabel("views in which the joint is occluded")
        ax.set_ylabel("MPJPE (mm)")
        ax.legend(fontsize=8)
        save(fig, "by_occluded_views.png", "occluded")
    eg = results.get("error_groups")
    if eg:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        G = len(eg["frames"])
        k = len(eg["mpjpe_mm"])
        width = 0.8 / max(k, 1)
        for i, (name, vals) in enumerate(eg["mpjpe_mm"].items()):
            ax.bar([g + i * width for g in range(G)], [v or 0 for v in vals], width, label=LABELS.get(name, name))
        ax.set_xticks([g + 0.4 - width / 2 for g in range(G)])
        ax.set_xticklabels([f"{_fmt(eg['edges_mm'][g], 0)}-{_fmt(eg['edges_mm'][g + 1], 0)}" for g in range(G)], fontsize=7)
        ax.set_xlabel("group by NoFuse per-frame MPJPE (mm)")
        ax.set_ylabel("MPJPE (mm)")
        ax.legend(fontsize=7)
        save(fig, "error_groups.png", "groups")
    sw = results.get("camera_sweep")
    if sw:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for name, vals in sw["mpjpe_mm"].items():
            ax.plot(sw["views"], [float("nan") if v is None else v for v in vals], marker="o", label=LABELS.get(name, name))
        ax.set_xlabel("number of cameras")
        ax.set_ylabel("MPJPE (mm)")
        ax.legend(fontsize=8)
        save(fig, "camera_sweep.png", "sweep")
    we = results.get("weight_examples")
    if we:
        n = len(we)
        fig, axes = plt.subplots(1, n, figsize=(3 * n, 2.8), squeeze=False)
        for ax, ex in zip(axes[0], we):
            V = len(ex["weights"])
            colors = ["C3" if o else ("C0" if i else "0.7") for o, i in zip(ex["occluded"], ex["in_image"])]
            ax.bar(range(V), ex["weights"], color=colors)
            ax.set_ylim(0, max(1.05, max(ex["weights"]) * 1.05))
            ax.set_xticks(range(V))
            ax.set_title(f"frame {ex['frame']} {ex['joint']}", fontsize=8)
            ax.set_xlabel("view (red: occluded)", fontsize=7)
        axes[0][0].set_ylabel("learned weight")
        save(fig, "weights.png", "weights")
    return made


def write_report(results: dict, out_dir: str | Path, json_path: str | Path | None = None) -> dict[str, Path]:
    """Write ``report.md``, ``results.json`` (and ``json_path`` if given) and the PNGs into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = dict(results, goals=goals(results))
    plots = plot_all(results, out)
    text = json.dumps(results, indent=1)
    write_text_atomic(out / "results.json", text)
    write_text_atomic(out / "report.md", markdown(results, plots))
    paths = {"report": out / "report.md", "json": out / "results.json", **{k: out / v for k, v in plots.items()}}
    if json_path:
        write_text_atomic(Path(json_path), text)
        paths["json_extra"] = Path(json_path)
    return paths
