"""The any-skeleton report: a weight net trained on some joints, applied to joints it never saw.

``python -m adafuse.eval.any_skeleton RESULTS_ALL RESULTS_SUBSET --out docs/any-skeleton`` reads two
``adafuse evaluate`` results (the same data and backbone; weight nets trained on all joints and on
``train_joints`` of ``--config``) and writes ``--out``.md / .json: per-joint MPJPE of NoFuse,
ScoreFuse and both AdaFuse nets, averaged over the joints the subset net was trained on and over the others
(scripts/any-skeleton.sh makes both inputs).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from adafuse.config import load_config
from adafuse.config.train import FusionTrainConfig
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError
from adafuse.eval.report import shown_path
from adafuse.io.atomic import write_text_atomic
from adafuse.io.export import write_json

COLUMNS = (("nofuse", "NoFuse"), ("scorefuse", "ScoreFuse"), ("adafuse_all", "AdaFuse, net on all joints"),
           ("adafuse_subset", "AdaFuse, net on the subset"))


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise AdafuseError(f"{path}: not a readable results JSON ({exc})") from None


def _mean(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return sum(kept) / len(kept) if kept else None


def compare(full: dict, subset: dict, train_joints: tuple[str, ...]) -> dict:
    """Per-joint and per-group MPJPE (mm) of the four columns; ``train_joints`` the subset net's joints."""
    per = {
        "nofuse": full["methods"]["nofuse"]["mpjpe_per_joint_mm"],
        "scorefuse": full["methods"]["scorefuse"]["mpjpe_per_joint_mm"],
        "adafuse_all": full["methods"]["adafuse"]["mpjpe_per_joint_mm"],
        "adafuse_subset": subset["methods"]["adafuse"]["mpjpe_per_joint_mm"],
    }
    held_out = tuple(j for j in OCCLUSION_PERSON if j not in train_joints)
    groups = {name: {k: _mean([per[k].get(j) for j in joints]) for k in per}
              for name, joints in (("trained", train_joints), ("held_out", held_out), ("all", OCCLUSION_PERSON))}
    return {"train_joints": list(train_joints), "held_out_joints": list(held_out), "per_joint_mm": per,
            "groups_mm": groups, "frames": full["methods"]["adafuse"].get("frames"),
            "settings": full.get("settings", {})}


def markdown(res: dict) -> str:
    f = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    head = "| joints | " + " | ".join(label for _, label in COLUMNS) + " |"
    rule = "|---" * (len(COLUMNS) + 1) + "|"
    g = res["groups_mm"]
    rows = [f"| {name} | " + " | ".join(f(g[key][k]) for k, _ in COLUMNS) + " |"
            for key, name in (("trained", "trained on (subset)"), ("held_out", "held out (never in its loss)"),
                              ("all", "all 15"))]
    joints = [f"| {j}{'' if j in res['train_joints'] else ' (held out)'} | "
              + " | ".join(f(res["per_joint_mm"][k].get(j)) for k, _ in COLUMNS) + " |" for j in OCCLUSION_PERSON]
    ga, gs = g["held_out"]["adafuse_all"], g["held_out"]["adafuse_subset"]
    change = "-" if ga is None or gs is None else f"{100 * (gs / ga - 1):+.1f} %"
    s = res["settings"]
    return "\n".join([
        "# One weight net for any skeleton", "",
        "The weight net is shared over joints (one heatmap's appearance + its geometry across views), so it can be",
        "applied to joints it was never trained on. Two nets on the same data and backbone: one trained on all 15",
        f"joints, one on {len(res['train_joints'])} ({', '.join(res['train_joints'])}); both evaluated on every joint",
        f"(data `{shown_path(s.get('data'))}` split `{s.get('split')}`, {res['frames']} frames, {s.get('views')} views, backbone",
        f"`{shown_path(s.get('backbone'))}`). Made by `scripts/any-skeleton.sh`. MPJPE in mm, mean over the joints of each row.", "",
        head, rule, *rows, "",
        f"On the held-out joints the subset net's AdaFuse is {change} against the net trained on them.", "",
        "Per joint:", "", head, rule, *joints, ""])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m adafuse.eval.any_skeleton", description=__doc__.splitlines()[0])
    p.add_argument("full", type=Path, help="results JSON with the all-joints weight net")
    p.add_argument("subset", type=Path, help="results JSON with the subset weight net")
    p.add_argument("--config", type=Path, default=Path("configs/experiment/any-skeleton.toml"),
                   help="the subset net's training config (its train_joints)")
    p.add_argument("--out", type=Path, required=True, help="output stem: writes STEM.md and STEM.json")
    args = p.parse_args(argv)
    full, subset = _read(args.full), _read(args.subset)
    joints = load_config(args.config, FusionTrainConfig).train_joints
    if not joints:
        raise AdafuseError(f"{args.config}: train_joints is empty (the subset net was trained on every joint)")
    res = compare(full, subset, tuple(joints))
    write_json(args.out.with_suffix(".json"), res)
    write_text_atomic(args.out.with_suffix(".md"), markdown(res))
    print(f"any-skeleton: {args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
