"""``adafuse evaluate-people``: several people, measured with the field's metrics on synthetic keypoint scenes.

Scenes (``adafuse.people.synthetic``, drawn from ``--seed``): rings of 4 and 8 cameras (1000 x 800 px, lens
distortion), sequences of 2, 3 and 4 people walking their own non-intersecting lanes and occluding each other as
seen from the cameras (a joint inside a nearer person's box is missing or detected badly, with a low confidence),
2 px noise, 5 % missing joints, candidates shuffled. These are 2D *keypoint* scenes (no rendered images, so no
backbone): each method runs through ``adafuse infer --people auto`` (association, tracking, heatmaps rendered from
the keypoints, the engine) exactly as a user runs it on OpenPose JSON; the same sequences with their first person
alone give each method's single-person figure.

Metrics (``ground truth``: the people seen by at least two cameras in the frame):

- ``pcp``: PCP per person, Shelf/Campus protocol: a part is correct when the mean distance of its two end joints
  to the truth is at most half the part's true length; parts: torso (root-neck), upper/lower arms and legs (9;
  our 15 joints have no head). Each true person's PCP over its frames (a person not reconstructed in a frame
  counts its parts wrong); ``pcp`` is the mean over people.
- ``mpjpe_mm``: of the matched people (per frame, Hungarian matching on MPJPE, gated at ``MATCH_MM``).
- ``ap``: AP at 25, 50, 100, 150 mm (Panoptic protocol, as VoxelPose): predictions of all frames ranked by score
  (mean views per joint x fraction of joints triangulated), each a true positive when its nearest unmatched true
  person of the frame is within the threshold (MPJPE), area under the interpolated precision-recall curve.
- ``missed`` / ``false``: true people with no match, reconstructed people with no match (person-frames, and as a
  fraction of true / reconstructed person-frames).
- ``id_switches_per_1000_frames``: per true person, changes of the matched track ID between matched frames.

Writes ``--json`` (default ``docs/multiperson.json``) and the section between ``<!-- evaluate-people -->`` markers
of ``--report`` (default ``docs/multiperson.md``; appended when the markers are not there).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError

MATCH_MM = 500.0
AP_THRESHOLDS = (25, 50, 100, 150)
_J = {n: i for i, n in enumerate(OCCLUSION_PERSON)}
PARTS = (("root", "neck"), ("lshoulder", "lelbow"), ("lelbow", "lwrist"), ("rshoulder", "relbow"),
         ("relbow", "rwrist"), ("lhip", "lknee"), ("lknee", "lankle"), ("rhip", "rknee"), ("rknee", "rankle"))
PART_IDX = np.array([[_J[a], _J[b]] for a, b in PARTS])
METHODS = ("nofuse", "heuristicfuse", "scorefuse", "ransac", "adafuse")
MARK = "<!-- evaluate-people -->"


# ---- metrics (pure NumPy) -----------------------------------------------------------------------------------------

def pair_mpjpe(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Mean per-joint error between every prediction and every truth of one frame.

    Args:
        pred: (R, J, 3) predicted joints (NaN = missing); gt: (G, J, 3) true joints.

    Returns:
        (R, G) mean distance over the joints the prediction has (inf where it has none).
    """
    d = np.linalg.norm(pred[:, None] - gt[None], axis=-1)  # (R, G, J)
    ok = np.isfinite(d)
    n = ok.sum(-1)
    return np.where(n > 0, np.where(ok, d, 0.0).sum(-1) / np.maximum(n, 1), np.inf)


def match_frame(pred: np.ndarray, gt: np.ndarray, gate: float) -> list[tuple[int, int]]:
    """(prediction, truth) pairs of one frame: Hungarian matching on ``pair_mpjpe``, pairs above ``gate`` dropped."""
    from scipy.optimize import linear_sum_assignment

    if len(pred) == 0 or len(gt) == 0:
        return []
    cost = pair_mpjpe(pred, gt)
    r, c = linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e12))
    return [(int(a), int(b)) for a, b in zip(r, c) if cost[a, b] <= gate]


def pcp_correct(pred: np.ndarray, gt: np.ndarray, parts: np.ndarray = PART_IDX) -> np.ndarray:
    """Shelf/Campus PCP: (..., J, 3) prediction and truth -> (..., n_parts) bool, the part is correct.

    A part (a, b) is correct when (|p_a - g_a| + |p_b - g_b|) / 2 <= 0.5 |g_a - g_b|; a missing joint makes it
    wrong.
    """
    e = np.linalg.norm(pred - gt, axis=-1)  # (..., J)
    length = np.linalg.norm(gt[..., parts[:, 0], :] - gt[..., parts[:, 1], :], axis=-1)
    mean_end = (e[..., parts[:, 0]] + e[..., parts[:, 1]]) / 2
    return np.isfinite(mean_end) & (mean_end <= 0.5 * length)


def average_precision(scores: np.ndarray, mpjpe_to_nearest: Sequence[np.ndarray], frame_of: np.ndarray,
                      n_gt: int, threshold: float) -> float:
    """Panoptic-protocol AP at one threshold.

    Args:
        scores: (N,) score of each prediction (all frames).
        mpjpe_to_nearest: for each prediction, (G_f,) its MPJPE to every true person of its frame.
        frame_of: (N,) frame index of each prediction.
        n_gt: number of true person-frames.
        threshold: metres (or the unit of the errors).

    Returns:
        The area under the precision-recall curve with precision made monotone (VOC style); 0 when n_gt is 0.
    """
    if n_gt == 0:
        return 0.0
    order = np.argsort(-np.asarray(scores), kind="stable")
    taken: dict[int, set[int]] = {}
    tp = np.zeros(len(order))
    for k, i in enumerate(order):
        d = np.asarray(mpjpe_to_nearest[i], dtype=np.float64)
        used = taken.setdefault(int(frame_of[i]), set())
        free = [g for g in np.argsort(d) if g not in used]
        if free and d[free[0]] <= threshold:
            tp[k] = 1
            used.add(int(free[0]))
    ctp = np.cumsum(tp)
    recall = ctp / n_gt
    precision = ctp / np.arange(1, len(order) + 1)
    r = np.concatenate([[0.0], recall, [recall[-1] if len(recall) else 0.0]])
    p = np.concatenate([[0.0], precision, [0.0]])
    for i in range(len(p) - 2, -1, -1):
        p[i] = max(p[i], p[i + 1])
    return float(np.sum((r[1:] - r[:-1]) * p[1:]))


def identity_switches(ids: np.ndarray) -> int:
    """Changes of the matched ID of one true person over its frames (ids: (T,) int, -1 = unmatched, skipped)."""
    seen = ids[ids >= 0]
    return int((seen[1:] != seen[:-1]).sum()) if len(seen) > 1 else 0


def score_sequence(gt: np.ndarray, gt_seen: np.ndarray, pred: np.ndarray, pred_ids: Sequence[int],
                   pred_score: np.ndarray) -> dict:
    """Every count of one sequence.

    Args:
        gt: (T, P, J, 3) true joints; gt_seen: (T, P) bool, the person is seen by >= 2 cameras (evaluated).
        pred: (T, R, J, 3) reconstructed joints (NaN where not reconstructed); pred_ids: (R,) track IDs.
        pred_score: (T, R) the AP score of each reconstructed person-frame.

    Returns:
        Sums and lists to pool over sequences (``pool``).
    """
    T, P = gt_seen.shape
    have = np.isfinite(pred).all(-1).any(-1)  # (T, R)
    out = {"pcp_parts": np.zeros((P, 2)), "err_sum": 0.0, "err_n": 0, "missed": 0, "false": 0, "gt_n": 0,
           "pred_n": 0, "switches": 0, "frames": T, "ap_scores": [], "ap_dists": [], "ap_frames": []}
    ids = np.full((T, P), -1)
    for t in range(T):
        g_idx = np.nonzero(gt_seen[t])[0]
        r_idx = np.nonzero(have[t])[0]
        m = match_frame(pred[t, r_idx], gt[t, g_idx], MATCH_MM / 1000)
        out["gt_n"] += len(g_idx)
        out["pred_n"] += len(r_idx)
        out["missed"] += len(g_idx) - len(m)
        out["false"] += len(r_idx) - len(m)
        matched = {g_idx[b]: r_idx[a] for a, b in m}
        for p in g_idx:
            r = matched.get(p)
            ok = pcp_correct(pred[t, r], gt[t, p]) if r is not None else np.zeros(len(PARTS), bool)
            out["pcp_parts"][p] += (ok.sum(), len(PARTS))
            if r is not None:
                ids[t, p] = pred_ids[r]
                e = np.linalg.norm(pred[t, r] - gt[t, p], axis=-1)
                out["err_sum"] += float(np.nanmean(e))
                out["err_n"] += 1
        d = pair_mpjpe(pred[t, r_idx], gt[t, g_idx]) if len(g_idx) else np.zeros((len(r_idx), 0))
        for k, r in enumerate(r_idx):
            out["ap_scores"].append(float(pred_score[t, r]))
            out["ap_dists"].append(d[k])
            out["ap_frames"].append(t)
    out["switches"] = sum(identity_switches(ids[:, p]) for p in range(P))
    out["pcp_people"] = [float(a / b) for a, b in out["pcp_parts"] if b > 0]
    return out


def pool(parts: Sequence[dict]) -> dict:
    """Pool ``score_sequence`` outputs into the reported figures."""
    scores, dists, frames = [], [], []
    offset = 0
    for s in parts:
        scores += s["ap_scores"]
        dists += s["ap_dists"]
        frames += [f + offset for f in s["ap_frames"]]
        offset += s["frames"]
    gt_n = sum(s["gt_n"] for s in parts)
    pred_n = sum(s["pred_n"] for s in parts)
    err_n = sum(s["err_n"] for s in parts)
    people = [x for s in parts for x in s["pcp_people"]]
    fr = np.asarray(frames)
    return {
        "pcp": float(np.mean(people)) if people else None,
        "pcp_per_person_min": float(np.min(people)) if people else None,
        "mpjpe_mm": 1000 * sum(s["err_sum"] for s in parts) / err_n if err_n else None,
        "ap": {str(th): average_precision(np.asarray(scores), dists, fr, gt_n, th / 1000) for th in AP_THRESHOLDS},
        "missed": sum(s["missed"] for s in parts), "missed_fraction": sum(s["missed"] for s in parts) / max(gt_n, 1),
        "false": sum(s["false"] for s in parts), "false_fraction": sum(s["false"] for s in parts) / max(pred_n, 1),
        "true_person_frames": gt_n, "frames": offset,
        "id_switches": sum(s["switches"] for s in parts),
        "id_switches_per_1000_frames": 1000 * sum(s["switches"] for s in parts) / max(offset, 1),
    }


# ---- the runs -----------------------------------------------------------------------------------------------------

def make_sequences(views: int, n_seq: int, frames: int, seed: int):
    """Cameras and ``n_seq`` sequences of 2, 3, 4, 2, ... people: [(world (T, P, J, 3), detections)]."""
    from adafuse.people.synthetic import detect, ring_cameras, walking_people

    cams = ring_cameras(views, seed=seed)
    seqs = []
    for s in range(n_seq):
        rng = np.random.default_rng([seed, views, s])
        world = walking_people(frames, 2 + s % 3, rng)
        seqs.append((world, [detect(cams, world[t], rng) for t in range(frames)]))
    return cams, seqs


def run_method(cams, world: np.ndarray, dets, method: str, tmp: Path, weights: str | None) -> dict:
    """``adafuse infer --people auto --method METHOD`` on one written sequence; its counts (``score_sequence``)."""
    from adafuse.config.infer import InferConfig, PeopleConfig
    from adafuse.infer.pipeline import InferenceInputs, run_inference
    from adafuse.people.synthetic import write_scene

    calib, pose = write_scene(tmp / "scene", cams, dets)
    cfg = InferConfig(method=method, overlays=0, plot=False, fps=30.0, skeleton="OCCLUSION_PERSON",
                      people=PeopleConfig(count="auto"), weights=weights)
    res = run_inference(InferenceInputs(calib, tmp / f"out-{method}", [pose]), cfg, progress=False,
                        log=lambda m: None)
    people = res.people or [res]
    T = world.shape[0]
    if res.person_ids:
        pred = np.stack([r.joints_raw for r in people], 1)
        nv = np.stack([r.n_views for r in people], 1).astype(np.float64)
        valid = np.stack([r.valid for r in people], 1)
        score = np.where(valid, nv, 0.0).mean(-1)  # mean views per joint x fraction triangulated
    else:
        pred, score = np.full((T, 0) + world.shape[2:], np.nan), np.zeros((T, 0))
    seen = np.stack([(d.truth >= 0).sum(0) >= 2 for d in dets])  # (T, P)
    out = score_sequence(world, seen, pred, res.person_ids, score)
    out["method_ran"] = res.method
    return out


def evaluate(views_list: Sequence[int] = (4, 8), n_seq: int = 3, frames: int = 40, seed: int = 0,
             methods: Sequence[str] = METHODS, weights: str | None = None, log=print) -> dict:
    """Every method on every rig, several people and the single-person figure of the same sequences."""
    results: dict = {"scenes": {"views": list(views_list), "sequences": n_seq, "frames": frames, "seed": seed,
                                "people_per_sequence": [2 + s % 3 for s in range(n_seq)], "match_mm": MATCH_MM,
                                "parts": ["-".join(p) for p in PARTS], "kind": "keypoint scenes (no rendering)"},
                     "rigs": {}}
    t0 = time.perf_counter()
    for V in views_list:
        cams, seqs = make_sequences(V, n_seq, frames, seed)
        rig: dict = {}
        for method in methods:
            multi, single, ran = [], [], None
            with tempfile.TemporaryDirectory(prefix="adafuse-eval-people-") as tmp:
                for s, (world, dets) in enumerate(seqs):
                    r = run_method(cams, world, dets, method, Path(tmp) / f"m{s}", weights)
                    ran = r["method_ran"]
                    multi.append(r)
                    rng = np.random.default_rng([seed, V, s, 1])
                    from adafuse.people.synthetic import detect

                    alone = world[:, :1]
                    single.append(run_method(cams, alone, [detect(cams, alone[t], rng) for t in range(frames)],
                                             method, Path(tmp) / f"s{s}", weights))
            rig[method] = {"method_ran": ran, "several": pool(multi), "single_person": pool(single)}
            m, s1 = rig[method]["several"], rig[method]["single_person"]
            if m["mpjpe_mm"] and s1["mpjpe_mm"]:
                rig[method]["mpjpe_vs_single"] = m["mpjpe_mm"] / s1["mpjpe_mm"]
            log(f"{V} cameras, {method}: PCP {m['pcp']:.3f}, MPJPE {m['mpjpe_mm']:.1f} mm (alone "
                f"{s1['mpjpe_mm']:.1f}), AP@100 {m['ap']['100']:.3f}, missed {m['missed']}, false {m['false']}, "
                f"switches {m['id_switches']} ({time.perf_counter() - t0:.0f} s)")
        results["rigs"][str(V)] = rig
    results["seconds"] = round(time.perf_counter() - t0, 1)
    return results


# ---- report -------------------------------------------------------------------------------------------------------

def _f(x, nd=1, pct=False) -> str:
    if x is None:
        return "-"
    return f"{100 * x:.{nd}f}" if pct else f"{x:.{nd}f}"


def markdown(results: dict, command: str) -> str:
    sc = results["scenes"]
    lines = [MARK, "## Evaluation on synthetic multi-person scenes", "",
             f"`{command}` ({results['seconds']:.0f} s here) writes `docs/multiperson.json` and this section. "
             f"{sc['sequences']} sequences of {sc['frames']} frames per rig ({', '.join(map(str, sc['people_per_sequence']))} "
             "people), rings of " + " and ".join(map(str, sc["views"])) + " cameras; these are **2D keypoint "
             "scenes** of `adafuse.people.synthetic` (people occluding people, 2 px noise, 5 % missing joints), not "
             "rendered images: no backbone runs, each method goes through `adafuse infer --people auto` on the "
             "written OpenPose JSON (heatmaps rendered from the keypoints, then the engine). \"alone\": the same "
             "sequences with their first person only (the single-person figure). PCP over 9 parts (no head joint).",
             "", "| cameras | method | PCP % | min PCP % of a person | MPJPE mm | alone mm | ratio | AP@25 | AP@50 | "
             "AP@100 | AP@150 | missed | false | ID switches / 1000 frames |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for V, rig in results["rigs"].items():
        for method, r in rig.items():
            m, s = r["several"], r["single_person"]
            name = method if r["method_ran"] == method else f"{method} ({r['method_ran']})"
            lines.append(
                f"| {V} | {name} | {_f(m['pcp'], 1, True)} | {_f(m['pcp_per_person_min'], 1, True)} | "
                f"{_f(m['mpjpe_mm'])} | {_f(s['mpjpe_mm'])} | {_f(r.get('mpjpe_vs_single'), 2)} | "
                + " | ".join(_f(m["ap"][str(t)], 3) for t in AP_THRESHOLDS)
                + f" | {m['missed']} / {m['true_person_frames']} | {m['false']} | "
                f"{_f(m['id_switches_per_1000_frames'])} |")
    lines += ["", "Goals (issue 14, 8 cameras): PCP >= 97 %, AP@100 >= 95 %, ID switches <= 1 per 1,000 frames, "
              "AdaFuse MPJPE within 10 % of its single-person figure (ratio <= 1.10).", MARK]
    return "\n".join(lines)


def write_section(report: Path, section: str) -> None:
    from adafuse.io.atomic import atomic_open

    text = report.read_text() if report.is_file() else "# Several people\n"
    if text.count(MARK) >= 2:
        a = text.index(MARK)
        b = text.index(MARK, a + len(MARK)) + len(MARK)
        text = text[:a] + section + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    with atomic_open(report, "w") as f:
        f.write(text)


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--views", type=int, nargs="+", default=[4, 8], help="camera counts of the rings")
    parser.add_argument("--sequences", type=int, default=3, help="sequences per rig (2, 3, 4, 2, ... people)")
    parser.add_argument("--frames", type=int, default=40, help="frames per sequence")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--weights", help="AdaFuse weight-net checkpoint (default: the shipped one)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default="docs/multiperson.json", help="results JSON (default docs/multiperson.json)")
    parser.add_argument("--report", default="docs/multiperson.md",
                        help="markdown file whose evaluate-people section is written (default docs/multiperson.md)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 1 sequence of 12 frames per rig")
    parser.add_argument("--quiet", action="store_true", help="no line per method")


def main(args: argparse.Namespace) -> int:
    from adafuse.io.export import write_json

    from adafuse.config.infer import PeopleConfig

    need = PeopleConfig().min_frames  # --people auto keeps IDs present in at least this many frames
    if min(args.views) < 2 or args.sequences < 1 or args.frames < need:
        raise AdafuseError(f"need --views >= 2, --sequences >= 1, --frames >= {need} (people seen in fewer frames "
                           f"are not kept by --people auto); got {args.views}, {args.sequences}, {args.frames}")
    n_seq, frames = (1, 12) if args.quick else (args.sequences, args.frames)
    res = evaluate(args.views, n_seq, frames, args.seed, args.methods, args.weights,
                   log=(lambda m: None) if args.quiet else print)
    cmd = "adafuse evaluate-people" + (" --quick" if args.quick else "")
    res["command"] = cmd
    write_json(args.json, res)
    write_section(Path(args.report), markdown(res, cmd))
    print(f"wrote {args.json} and the evaluate-people section of {args.report}")
    return 0
