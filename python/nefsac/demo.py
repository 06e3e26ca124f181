"""Demo: estimate the relative pose of a synthetic driving scene and print it against the ground truth.

Run with ``python -m nefsac.demo`` (or ``scripts/demo`` from a checkout).
"""
from __future__ import annotations

import argparse

import numpy as np

import nefsac
from nefsac import synthetic


def _rot_err(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _t_err(ta: np.ndarray, tb: np.ndarray) -> float:
    c = abs(float(ta @ tb)) / (np.linalg.norm(ta) * np.linalg.norm(tb))
    return float(np.degrees(np.arccos(min(1.0, c))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--inlier-ratio", type=float, default=0.25)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    pair = synthetic.make_pair(kind="driving", n=args.n, inlier_ratio=args.inlier_ratio, noise_px=0.7,
                               seed=args.seed)
    print(f"Synthetic driving pair: {args.n} matches, inlier ratio {args.inlier_ratio}, noise 0.7 px")
    with np.printoptions(precision=4, suppress=True):
        print("true R:\n", pair.R, "\ntrue t:", pair.t)
    configs = [("nefsac, PROSAC on match quality, no filter", {}, True),
               ("nefsac, uniform sampling (no match quality), no filter", {}, False)]
    try:
        from nefsac.filter import available_models
        if "E_driving" in available_models():
            configs.insert(1, ("nefsac, PROSAC + NeFSAC filter 'driving' (adaptive)", {"filter": "driving"}, True))
            configs.append(("nefsac, uniform + NeFSAC filter 'driving' (adaptive)", {"filter": "driving"}, False))
    except Exception:  # filter module not available in this build
        pass
    for name, ov, use_quality in configs:
        res = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2,
                                        quality=pair.quality if use_quality else None, **ov)
        st = res.stats
        print(f"\n{name}: success={res.success} ({res.reason})")
        with np.printoptions(precision=4, suppress=True):
            print(" R:\n", res.R, "\n t:", res.t)
        tp = int((res.inliers & pair.inliers).sum())
        print(f" rotation error {_rot_err(res.R, pair.R):.3f} deg, translation error {_t_err(res.t, pair.t):.3f} deg")
        print(f" inliers {res.num_inliers} (true inliers found {tp}/{int(pair.inliers.sum())}); "
              f"{st['iterations']} samples, {st['models_evaluated']} models evaluated, "
              f"{st['samples_scored']} samples ranked by the filter ({st['samples_network']} by its network), "
              f"{1e3 * st['seconds_total']:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
