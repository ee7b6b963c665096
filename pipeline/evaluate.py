"""Scoring a shadowpair run against a scene's truth.

A run directory holds ``visibility_a.npy`` / ``visibility_b.npy`` (float32 H x W in
[0, 1], 1 off the receiving planes) and ``report.json`` with
``planes: [{"id": str, "homography_ab": 3x3, ...}]``.

Metrics (all on the pixels where the truth is finite, i.e. receiving-plane pixels):

* ``mae``: mean |pred - truth|.
* ``mae_shadow``: the same over pixels where truth < 0.98 or pred < 0.98
  (NaN when there are none).
* ``iou_umbra`` / ``iou_shadow``: IoU of {v < 0.5} / {v < 0.98} between pred and
  truth; 1 when both sets are empty.
* ``n_valid``, ``n_shadow`` (truth < 0.98).
* Homographies: transfer error |H_pred x - H_true x| in view-B pixels over the
  plane's view-A pixels (mean, median, max).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

UMBRA = 0.5
SHADOW = 0.98

__all__ = ["score_visibility", "score_homography", "evaluate_run", "format_table", "UMBRA", "SHADOW"]


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    if union == 0:
        return 1.0
    return float(np.logical_and(a, b).sum() / union)


def score_visibility(pred, truth) -> dict:
    """Score a predicted visibility map against a truth map with NaN outside the planes."""
    pred = np.asarray(pred, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if pred.shape != truth.shape:
        raise ValueError(f"visibility shape {pred.shape} does not match the truth's {truth.shape}")
    valid = np.isfinite(truth)
    p, t = pred[valid], truth[valid]
    if not np.all(np.isfinite(p)):
        raise ValueError("predicted visibility has non-finite values on receiving-plane pixels")
    n_valid = int(valid.sum())
    if n_valid == 0:
        return {"mae": float("nan"), "mae_shadow": float("nan"), "iou_umbra": 1.0, "iou_shadow": 1.0,
                "n_valid": 0, "n_shadow": 0}
    err = np.abs(p - t)
    sh = (t < SHADOW) | (p < SHADOW)
    return {
        "mae": float(err.mean()),
        "mae_shadow": float(err[sh].mean()) if sh.any() else float("nan"),
        "iou_umbra": _iou(p < UMBRA, t < UMBRA),
        "iou_shadow": _iou(p < SHADOW, t < SHADOW),
        "n_valid": n_valid,
        "n_shadow": int((t < SHADOW).sum()),
    }


def score_homography(H_pred_ab, H_true_ab, mask_a) -> dict:
    """Transfer error (view-B pixels) of H_pred vs H_true over the True pixels of mask_a."""
    Hp = np.asarray(H_pred_ab, dtype=np.float64)
    Ht = np.asarray(H_true_ab, dtype=np.float64)
    if Hp.shape != (3, 3) or Ht.shape != (3, 3):
        raise ValueError("homographies must be 3x3")
    mask = np.asarray(mask_a, dtype=bool)
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return {"mean": float("nan"), "median": float("nan"), "max": float("nan"), "n": 0}
    X = np.stack([xs, ys, np.ones_like(xs)], 0).astype(np.float64)

    def tr(H):
        q = H @ X
        with np.errstate(divide="ignore", invalid="ignore"):
            return q[:2] / q[2]
    e = np.linalg.norm(tr(Hp) - tr(Ht), axis=0)
    e = np.where(np.isfinite(e), e, np.inf)
    return {"mean": float(e.mean()), "median": float(np.median(e)), "max": float(e.max()), "n": int(len(xs))}


def _load_run(out_dir: Path, shape: tuple[int, int]):
    if not out_dir.is_dir():
        raise ValueError(f"run directory {out_dir} does not exist")
    missing = [f for f in ("visibility_a.npy", "visibility_b.npy", "report.json") if not (out_dir / f).is_file()]
    if missing:
        raise ValueError(f"run directory {out_dir} lacks {', '.join(missing)} (run `shadowpair run ... --out {out_dir}` first)")
    vis = {}
    for v in "ab":
        try:
            a = np.load(out_dir / f"visibility_{v}.npy")
        except Exception as exc:  # corrupt file
            raise ValueError(f"cannot read {out_dir / f'visibility_{v}.npy'}: {exc}") from None
        if a.shape != tuple(shape):
            raise ValueError(f"{out_dir / f'visibility_{v}.npy'} has shape {a.shape}, the scene is {tuple(shape)}")
        vis[v] = a
    try:
        report = json.loads((out_dir / "report.json").read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"cannot parse {out_dir / 'report.json'}: {exc}") from None
    return vis, report


def evaluate_run(out_dir, scene) -> dict:
    """Score the run in `out_dir` against `scene` (a pipeline.scenes.Scene).

    Returns {"scene", "out_dir", "views": {v: scores}, "baseline_point_b": {v: scores},
    "planes": {plane id: transfer error dict or {"missing": True}}}: each truth plane is
    scored under the run's plane of the same id, else under the run's plane assigned to it
    (:func:`_match_planes`; ``found_as`` names it)."""
    out_dir = Path(out_dir)
    vis, report = _load_run(out_dir, (scene.height, scene.width))
    result = {"scene": scene.name, "out_dir": str(out_dir), "views": {}, "baseline_point_b": {}, "planes": {}}
    tr = scene.truth
    for v in "ab":
        t = tr.get("vis", v)
        if t is None:
            result["views"][v] = None
            continue
        result["views"][v] = score_visibility(vis[v], t)
        pb = tr.get("vis_point_b", v)
        if pb is not None:
            result["baseline_point_b"][v] = score_visibility(np.where(np.isfinite(pb), pb, 1.0), t)
    pred_planes = {}
    for p in report.get("planes", []) or []:
        if isinstance(p, dict) and "id" in p and p.get("homography_ab") is not None:
            pred_planes[str(p["id"])] = p["homography_ab"]
    result["planes"], extra = _match_planes(scene, pred_planes)
    if extra:
        result["unmatched_planes"] = extra
    return result


# A truth plane is matched to a plane of the run only if that plane transfers its pixels
# within this (median, B px): a run that missed a plane must not be scored on another's.
MATCH_PX = 10.0


def _match_planes(scene, pred_planes: dict) -> tuple[dict, list[str]]:
    """Each truth plane's transfer error under the run's plane of the same id, else under the
    run's plane assigned to it: the assignment of the remaining planes with the least total
    median error (``scipy.optimize.linear_sum_assignment``), kept where that is within
    :data:`MATCH_PX` (an automatic run names its planes after what found them: ``markers 0,1``,
    ``plane1``). Returns the scores per truth plane and the run's planes left unmatched."""
    masks = [scene.truth.plane_id_a == k if scene.truth.plane_id_a is not None
             else np.ones((scene.height, scene.width), bool) for k in range(len(scene.planes))]
    out = {pl.id: score_homography(pred_planes[pl.id], pl.homography_ab, masks[k])
           for k, pl in enumerate(scene.planes) if pl.id in pred_planes}
    truths = [k for k, pl in enumerate(scene.planes) if pl.id not in out]
    left = [pid for pid in pred_planes if pid not in out]
    scores = {(k, pid): score_homography(pred_planes[pid], scene.planes[k].homography_ab, masks[k])
              for k in truths for pid in left}
    cost = np.array([[scores[k, pid]["median"] for pid in left] for k in truths]).reshape(len(truths), len(left))
    cost = np.where(np.isfinite(cost), cost, np.inf)
    used = set()
    if cost.size:
        rows, cols = linear_sum_assignment(np.minimum(cost, 1e12))
        for r, c in zip(rows, cols):
            if cost[r, c] <= MATCH_PX:
                out[scene.planes[truths[r]].id] = {**scores[truths[r], left[c]], "found_as": left[c]}
                used.add(left[c])
    return ({pl.id: out.get(pl.id, {"missing": True}) for pl in scene.planes},
            sorted(pid for pid in pred_planes if pid not in out and pid not in used))


def _f(x, nd=4):
    if x is None:
        return "-"
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{nd}f}"


def format_table(result: dict) -> str:
    """Plain-text table of an evaluate_run result."""
    lines = [f"scene {result.get('scene')}  run {result.get('out_dir')}"]
    cols = ("mae", "mae_shadow", "iou_umbra", "iou_shadow", "n_valid", "n_shadow")
    hdr = f"{'method':<16}{'view':<6}" + "".join(f"{c:>12}" for c in cols)
    lines += [hdr, "-" * len(hdr)]
    for name, key in (("shadowpair", "views"), ("point light C_B", "baseline_point_b")):
        for v in "ab":
            s = (result.get(key) or {}).get(v)
            if s is None:
                lines.append(f"{name:<16}{v:<6}" + "".join(f"{'-':>12}" for _ in cols))
            else:
                lines.append(f"{name:<16}{v:<6}" + "".join(f"{_f(s[c]):>12}" for c in cols))
    lines.append("")
    hdr2 = f"{'plane':<16}" + "".join(f"{c:>12}" for c in ("mean px", "median px", "max px", "n"))
    lines += [hdr2, "-" * len(hdr2)]
    for pid, s in (result.get("planes") or {}).items():
        if s.get("missing"):
            lines.append(f"{pid:<16}{'(not in report)':>24}")
        else:
            found = f"  (the run's {s['found_as']})" if "found_as" in s else ""
            lines.append(f"{pid:<16}" + "".join(f"{_f(s[c], 3):>12}" for c in ("mean", "median", "max", "n")) + found)
    if result.get("unmatched_planes"):
        lines.append(f"planes in the report but not in the scene: {', '.join(result['unmatched_planes'])}")
    return "\n".join(lines)
