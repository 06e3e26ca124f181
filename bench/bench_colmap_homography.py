"""nefsac.estimate_homography against cv2.findHomography(USAC_DEFAULT) and PoseLib on synthetic planar scenes.

    bench/bench_colmap_homography.py [--pairs 40] [--out FILE]

Per inlier ratio, ``--pairs`` scenes (tests/test_homography.py's generator: a plane seen by two cameras, 0.5 px
noise, 400 correspondences, threshold 2 px). Calls interleaved per pair (A/B/C), times single-threaded; the table
gives the median time and its ratio to nefsac's, the share of the true inliers found, and the median error of the
image corners mapped by H against the true H.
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=40)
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
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
