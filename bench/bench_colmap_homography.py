"""nefsac.estimate_homography against cv2.findHomography(USAC_DEFAULT) and PoseLib on synthetic and real planar
scenes.

    bench/bench_colmap_homography.py [--pairs 40] [--no-real] [--out FILE]

Per inlier ratio, ``--pairs`` scenes (tests/test_homography.py's generator: a plane seen by two cameras, 0.5 px
noise, 400 correspondences, threshold 2 px). Calls interleaved per pair (A/B/C), times single-threaded; the table
gives the median time and its ratio to nefsac's, the share of the true inliers found, and the median error of the
image corners mapped by H against the true H.

Real: Strecha fountain-P11's wall, every pair of views 1-3 apart (tests/test_homography_real.py: SIFT at half
resolution, the ground-truth H of the dominant plane from the true poses and a plane fitted to the triangulated
true matches; pairs where the plane holds under 40% of the true matches or under 150 points are left out). The
table gives the median time, the median over pairs of the median distance |H x1 - H_true x1| on the plane's
points (full-resolution pixels, threshold 2 px), the share of the plane's points among H's inliers, and the pairs
where that distance exceeds 5 px (another plane or a wrong H).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "tests"))

import cv2  # noqa: E402

import nefsac  # noqa: E402
from test_homography import _corner_error, _scene  # noqa: E402
import test_homography_real as real  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=40)
    ap.add_argument("--no-real", action="store_true", help="skip the real planar scenes (Strecha fountain-P11)")
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "colmap_homography_2026-12-24.md"))
    args = ap.parse_args()
    cv2.setNumThreads(1)
    try:
        import poselib
    except ImportError:
        poselib = None
    methods = {
        "nefsac": lambda a, b: (lambda r: (r.H, r.inliers))(nefsac.estimate_homography(a, b, threshold=2.0)),
        "cv2 USAC_DEFAULT": lambda a, b: (lambda r: (r[0], r[1].ravel().astype(bool)))(
            cv2.findHomography(a, b, cv2.USAC_DEFAULT, 2.0)),
    }
    if poselib is not None:
        methods["PoseLib"] = lambda a, b: (lambda r: (np.asarray(r[0]), np.asarray(r[1]["inliers"], bool)))(
            poselib.estimate_homography(a, b, {"max_reproj_error": 2.0}, {}))
    lines = ["# Homography: nefsac vs OpenCV USAC_DEFAULT vs PoseLib (synthetic planar scenes)", "",
             f"`bench/bench_colmap_homography.py --pairs {args.pairs}`: 400 correspondences, 0.5 px noise, threshold "
             "2 px, single thread, calls interleaved per pair; times are medians (compare the ratios: the machine "
             "is shared).", "",
             "| inlier ratio | method | median ms | time / nefsac | true inliers found | median corner error px |",
             "|---|---|---|---|---|---|"]
    for ratio in (0.8, 0.5, 0.3):
        rec = {k: ([], [], []) for k in methods}
        for s in range(args.pairs):
            x1, x2, H, inl = _scene(1000 + s, outliers=1 - ratio)
            for k, f in methods.items():
                t0 = time.perf_counter()
                Hk, m = f(x1, x2)
                rec[k][0].append(time.perf_counter() - t0)
                rec[k][1].append((m & inl).sum() / inl.sum())
                rec[k][2].append(_corner_error(Hk, H) if Hk is not None else float("inf"))
        base = statistics.median(rec["nefsac"][0])
        for k, (t, found, err) in rec.items():
            lines.append(f"| {ratio} | {k} | {1e3 * statistics.median(t):.3f} | {statistics.median(t) / base:.2f} | "
                         f"{100 * np.mean(found):.1f}% | {statistics.median(err):.2f} |")
    if not args.no_real and real.FOUNTAIN.is_dir():
        lines += _real_rows(methods)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(args.out)
    return 0


def _real_rows(methods) -> list:
    pairs = real.fountain_pairs([(i, i + g) for g in (1, 2, 3) for i in range(11 - g)])
    rec = {k: ([], [], [], 0) for k in methods}
    used = 0
    for p in pairs:
        x1, x2 = real.half_resolution_matches(p)
        H_gt, plane, n_true = real.plane_ground_truth(p, x1, x2)
        if len(plane) < max(150, 0.4 * n_true):
            continue
        used += 1
        for k, f in methods.items():
            t0 = time.perf_counter()
            Hk, m = f(x1, x2)
            dt = time.perf_counter() - t0
            e = float(np.median(np.linalg.norm(real.transfer(Hk, x1[plane]) - real.transfer(H_gt, x1[plane]),
                                               axis=1))) if Hk is not None else float("inf")
            t, err, found, bad = rec[k]
            t.append(dt)
            err.append(e)
            found.append(float(np.mean(m[plane])))
            rec[k] = (t, err, found, bad + int(not e <= 5.0))
    lines = ["", f"## Real planar scenes: Strecha fountain-P11, {used} of {len(pairs)} pairs of views 1-3 apart", "",
             "| method | median ms | time / nefsac | median plane error px | plane points found | pairs off (> 5 px) |",
             "|---|---|---|---|---|---|"]
    base = statistics.median(rec["nefsac"][0])
    for k, (t, err, found, bad) in rec.items():
        lines.append(f"| {k} | {1e3 * statistics.median(t):.3f} | {statistics.median(t) / base:.2f} | "
                     f"{statistics.median(err):.2f} | {100 * np.mean(found):.1f}% | {bad} |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
