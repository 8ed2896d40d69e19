"""Choose the ``default`` preset's per-class settings for Car and Cyclist on the KITTI *train* split.

Never touches val. For each class, every combination of a small grid around ``default``'s own settings is
tracked on the train split (PointRCNN detections of that class, ORB-SLAM3 poses) and evaluated with TrackEval
(car: ``Kitti2DBox``; cyclist: reidmot's extension, see ``reidmot.eval.kitti.EXTENDED_CLASSES``). The
best row has the highest combined HOTA (ties: fewer IDSW, then the earlier grid row). Its per-sequence HOTA
is compared with ``default``'s base settings (the values every class had before) as a paired difference
with a 95 % t interval over the train sequences that hold the class. The best row is *adopted* only when
that interval lies above zero; otherwise the class keeps the base settings (a gain within the noise of a
ten-sequence split is not a gain). Output: a JSON with every row and a Markdown table.

    PYTHONPATH=src python scripts/select_per_class_default.py \
        --kitti-root ../shared/data/kitti/tracking --detections ../shared/data/kitti/detections \
        --poses ../shared/data/kitti/poses/orbslam3 --out results/select_per_class
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import tempfile
from pathlib import Path

from reidmot.online.run import RunSettings, evaluate_run, track_run
from reidmot.tracking.config import get_preset

# the grid per class: field -> values (the first value of each is default's base setting where it has one)
GRIDS: dict[str, dict[str, list]] = {
    "Car": {
        "geometry": [("giou_3d", 0.0), ("giou_3d", -0.2)],
        "min_hits": [3, 1],
        "max_age": [10, 4, 2],
        "output_min_score": [2.0, None, 3.0, 4.0],
    },
    "Cyclist": {
        "geometry": [("giou_3d", 0.0), ("giou_3d", -0.2), ("dist_3d", -2.0)],
        "min_hits": [3, 1],
        "max_age": [10, 4],
        "output_min_score": [2.0, None, 3.0, 4.0],
    },
}
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228,
        11: 2.201, 12: 2.179}


def overrides(combo: dict) -> dict:
    out = dict(combo)
    metric, thr = out.pop("geometry")
    return dict(out, geometry_metric=metric, geometry_threshold=thr)


def sequences_with(kitti_root: str, seqs, cls: str) -> list[str]:
    """The sequences whose ground truth holds at least one object of class ``cls``."""
    labels = Path(kitti_root) / "training" / "label_02"
    return [s for s in seqs if any(line.split()[2:3] == [cls] for line in (labels / f"{s}.txt").read_text().splitlines())]


def paired_interval(a: dict, b: dict, seqs: list[str]) -> tuple[float, float, float, int]:
    """Mean of per-sequence a − b and its 95 % t interval over ``seqs``."""
    d = [a[s]["HOTA"] - b[s]["HOTA"] for s in seqs]
    n = len(d)
    mean = sum(d) / n
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1)) if n > 1 else float("nan")
    half = T975.get(n - 1, 1.96) * sd / math.sqrt(n)
    return mean, mean - half, mean + half, n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kitti-root", required=True)
    ap.add_argument("--detections", required=True, help="parent folder of pointrcnn_<Class> folders")
    ap.add_argument("--poses", required=True)
    ap.add_argument("--classes", default="Car,Cyclist")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    base = get_preset("default").replace(per_class={})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report: dict = {"split": "train", "base": base.to_dict(), "classes": {}}
    lines = []
    for cls in args.classes.split(","):
        grid = GRIDS[cls]
        keys = list(grid)
        rows = []
        for values in itertools.product(*(grid[k] for k in keys)):
            combo = overrides(dict(zip(keys, values, strict=True)))
            cfg = base.with_class_override(cls, **combo)
            settings = RunSettings(kitti_root=args.kitti_root, detections=args.detections, split="train",
                                   classes=(cls,), poses=args.poses)
            with tempfile.TemporaryDirectory() as tmp:
                track_run(settings, cfg, tmp, progress=False, log=lambda _m: None)
                m = evaluate_run(tmp, args.kitti_root, "train", classes=(cls.lower(),))[cls.lower()]
            c = m["COMBINED"]
            rows.append({"overrides": combo, "combined": c, "per_sequence": m})
            print(cls, combo, f"HOTA {c['HOTA']:.2f} IDSW {c['IDSW']}", flush=True)
        best_i = max(range(len(rows)), key=lambda i: (rows[i]["combined"]["HOTA"], -rows[i]["combined"]["IDSW"], -i))
        best, ref = rows[best_i], rows[0]  # row 0: default's base settings
        seqs = sequences_with(args.kitti_root, [q for q in ref["per_sequence"] if q != "COMBINED"], cls)
        mean, lo, hi, n = paired_interval(best["per_sequence"], ref["per_sequence"], seqs)
        adopted = best["overrides"] if lo > 0 else {}
        report["classes"][cls] = {
            "grid": {k: [list(v) if isinstance(v, tuple) else v for v in vs] for k, vs in grid.items()},
            "best": best["overrides"], "best_train": best["combined"], "base_train": ref["combined"],
            "adopted": adopted,
            "paired_hota_difference": {"mean": mean, "ci95": [lo, hi], "sequences": seqs},
            "rows": [{"overrides": r["overrides"], "combined": r["combined"]} for r in rows],
        }
        lines.append(f"### {cls} (KITTI train, {len(rows)} settings)\n")
        lines.append("| overrides | HOTA | DetA | AssA | MOTA | IDSW | IDF1 |\n|---|---|---|---|---|---|---|")
        for i, r in sorted(enumerate(rows), key=lambda ir: -ir[1]["combined"]["HOTA"])[:10]:
            c = r["combined"]
            tag = " **(best)**" if i == best_i else " (base)" if i == 0 else ""
            lines.append(f"| {', '.join(f'{k}={v}' for k, v in r['overrides'].items())}{tag} | {c['HOTA']:.2f} | "
                         f"{c['DetA']:.2f} | {c['AssA']:.2f} | {c['MOTA']:.2f} | {c['IDSW']} | {c['IDF1']:.2f} |")
        lines.append(f"\nbest − base, per-sequence HOTA: {mean:+.2f} (95 % CI {lo:+.2f} … {hi:+.2f}, {n} sequences "
                     f"{', '.join(seqs)}); adopted: {adopted or 'base settings (interval not above 0)'}\n")
    (out / "selection.json").write_text(json.dumps(report, indent=1, default=str))
    (out / "selection.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
