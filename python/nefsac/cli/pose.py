"""``nefsac pose``: the relative pose (or F) of two images: SIFT matches, the estimate, its inliers and timings."""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np

from ..eval.methods import MethodError, convert_option, filter_usage, option_types, parse_kv
from ._common import (MAX_FEATURES, CLIError, _bounded, _dump_json, _existing_file, _Formatter, _positive_int, _ratio,
                      _threshold, parse_intrinsics, read_calibration)


def register(sub) -> argparse.ArgumentParser:
    """Add the ``pose`` subcommand to ``sub``."""
    q = sub.add_parser("pose", help="relative pose (or F) of two images", formatter_class=_Formatter,
                       description="SIFT-match two images and estimate E (5-point, needs intrinsics) or F "
                       "(7-point); prints R, t (or F), the inliers and timings. Intrinsics: --K fx,fy,cx,cy, "
                       "--K with 9 numbers (a row-major 3x3 matrix), or --calib FILE (a KITTI calib.txt, a 3x3 "
                       "text matrix or a Strecha .camera file). The second camera defaults to the first.")
    q.add_argument("image1", metavar="IMG1")
    q.add_argument("image2", metavar="IMG2")
    q.add_argument("--K", default=None, help="intrinsics of camera 1: fx,fy,cx,cy or 9 numbers")
    q.add_argument("--K2", default=None, help="intrinsics of camera 2 (default: --K)")
    q.add_argument("--calib", default=None, help="calibration file of camera 1")
    q.add_argument("--calib2", default=None, help="calibration file of camera 2")
    q.add_argument("--problem", default="E", type=str.upper, choices=("E", "F"))
    q.add_argument("--filter", default=None, help="NeFSAC sample filter: auto (the default: the shipped model of "
                   "the camera's domain), none (the plain estimator), a model name (driving, photo, ...) or a model file")
    q.add_argument("--threshold", type=_threshold, default=1.0, help="inlier threshold (pixels)")
    q.add_argument("--option", "-o", action="append", default=None, metavar="KEY=VALUE",
                   help="any RansacOptions field, e.g. -o score=magsac++ (repeatable)")
    q.add_argument("--ratio", type=_ratio, default=0.8, help="Lowe ratio-test threshold")
    q.add_argument("--max-features", type=_bounded(int, 1, MAX_FEATURES, f"an integer in [1, {MAX_FEATURES}]"), default=8000,
                   help="SIFT keypoints per image")
    q.add_argument("--rootsift", action=argparse.BooleanOptionalAction, default=True, help="RootSIFT descriptors")
    q.add_argument("--mutual", action="store_true", help="mutual nearest neighbours only")
    q.add_argument("--cache", default=None, help="match cache folder (default: no cache)")
    q.add_argument("--show", default=None, metavar="OUT.png", help="draw the inlier matches side by side")
    q.add_argument("--show-outliers", action="store_true", help="also draw the outliers (red) in --show")
    q.add_argument("--max-draw", type=_positive_int, default=200, help="at most this many matches drawn")
    q.add_argument("--json", action="store_true", help="print the result as JSON on stdout (with the matches x1, x2 "
                   "in pixels and the inlier mask over them)")
    q.set_defaults(func=cmd_pose)
    return q


def _camera(args, which: int) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    k_text = args.K if which == 1 else args.K2
    calib = args.calib if which == 1 else args.calib2
    flag_k, flag_c = ("--K", "--calib") if which == 1 else ("--K2", "--calib2")
    if k_text is not None and calib is not None:
        raise CLIError(f"give either {flag_k} or {flag_c}, not both")
    if k_text is not None:
        return parse_intrinsics(k_text, flag_k), None
    if calib is not None:
        return read_calibration(calib, flag_c)
    return None, None



def _draw_matches(img1: str, img2: str, x1, x2, inliers, out: str, max_draw: int, outliers: bool,
                  title: str) -> Path:
    import cv2  # noqa: PLC0415
    a = cv2.imread(img1, cv2.IMREAD_COLOR)
    b = cv2.imread(img2, cv2.IMREAD_COLOR)
    h = max(a.shape[0], b.shape[0])
    pad = lambda im: cv2.copyMakeBorder(im, 0, h - im.shape[0], 0, 0, cv2.BORDER_CONSTANT, value=(0, 0, 0))  # noqa
    canvas = np.hstack([pad(a), pad(b)])
    off = np.array([a.shape[1], 0.0])
    rng = np.random.default_rng(0)
    inl = np.flatnonzero(inliers)
    if outliers:
        out_idx = np.flatnonzero(~inliers)
        if len(out_idx) > max_draw:
            out_idx = rng.choice(out_idx, max_draw, replace=False)
        for i in out_idx:
            p, q = tuple(np.round(x1[i]).astype(int)), tuple(np.round(x2[i] + off).astype(int))
            cv2.line(canvas, p, q, (0, 0, 230), 1, cv2.LINE_AA)
    if len(inl) > max_draw:
        inl = rng.choice(inl, max_draw, replace=False)
    for i in inl:
        colour = tuple(int(c) for c in rng.integers(60, 256, 3))
        p, q = tuple(np.round(x1[i]).astype(int)), tuple(np.round(x2[i] + off).astype(int))
        cv2.line(canvas, p, q, colour, 1, cv2.LINE_AA)
        cv2.circle(canvas, p, 3, colour, 1, cv2.LINE_AA)
        cv2.circle(canvas, q, 3, colour, 1, cv2.LINE_AA)
    scale = max(0.5, canvas.shape[1] / 2400.0)
    for col, th in (((0, 0, 0), 4), ((255, 255, 255), 1)):
        cv2.putText(canvas, title, (10, int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * scale, col,
                    max(1, int(th * scale)), cv2.LINE_AA)
    outp = Path(out)
    if outp.parent and not outp.parent.exists():
        outp.parent.mkdir(parents=True, exist_ok=True)
    try:
        ok = cv2.imwrite(str(outp), canvas)
    except cv2.error as e:
        raise CLIError(f"--show: cannot write {out}: {str(e).strip().splitlines()[-1]}") from None
    if not ok:
        raise CLIError(f"--show: cannot write {out} (unsupported extension or folder not writable)")
    return outp



def _option_json(v: Any) -> Any:
    """An option's value for JSON: a loaded model (SampleFilter, CorrespondencePrior) as its file's path."""
    if hasattr(v, "_native"):
        return str(getattr(v, "path", None) or type(v).__name__)
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    return v



def cmd_pose(args) -> int:
    import nefsac  # noqa: PLC0415
    from ..data.matching import match_sift, undistort_points  # noqa: PLC0415
    from ..options import RansacOptions, _check_model  # noqa: PLC0415

    problem = args.problem.upper()
    img1 = _existing_file(args.image1, "image")
    img2 = _existing_file(args.image2, "image")
    K1, d1 = _camera(args, 1)
    K2, d2 = _camera(args, 2)
    if K2 is None:
        K2, d2 = K1, d1
    if problem == "E" and K1 is None:
        raise CLIError("--problem E needs the intrinsics: --K fx,fy,cx,cy, --K '9 numbers' or --calib FILE "
                       "(or use --problem F)")
    overrides: Dict[str, Any] = {"threshold": args.threshold}
    types = option_types()
    for kv in args.option or []:
        try:
            for k, v in parse_kv(f"--option {kv}", kv):
                overrides[k] = convert_option(f"--option {kv}", k, v, types)
        except MethodError as e:
            raise CLIError(str(e), code=e.code) from None
    # the filter and the prior are the estimate's arguments (-o filter=... and -o filter_prior=... name them too)
    flt = overrides.pop("filter", "auto")
    pri = overrides.pop("filter_prior", True)
    if args.filter is not None:
        flt = convert_option(f"--filter {args.filter}", "filter", args.filter, types)
    try:
        opts = RansacOptions(**overrides)
        _check_model("prior", pri)
    except ValueError as e:
        raise CLIError(f"--option: {e}") from None
    # filter='auto' (the default) picks its model from the camera in the call: nothing to preload
    flt_name = flt
    if flt is not None and not (isinstance(flt, str) and flt == "auto"):
        from ..filter import SampleFilter  # noqa: PLC0415
        try:
            flt = SampleFilter.load(flt, problem=problem)
        except (OSError, ValueError) as e:
            raise CLIError(f"--filter {args.filter or flt}: {e}") from None

    t0 = time.perf_counter()
    try:
        m = match_sift(img1, img2, max_features=args.max_features, ratio=args.ratio, rootsift=args.rootsift,
                       mutual=args.mutual, cache=args.cache if args.cache else None)
    except OSError as e:
        raise CLIError(str(e)) from None
    match_ms = 1e3 * (time.perf_counter() - t0)
    x1, x2, q = m.x1, m.x2, m.quality
    if d1 is not None:
        x1 = undistort_points(x1, K1, d1)
    if d2 is not None:
        x2 = undistort_points(x2, K2, d2)
    need = 5 if problem == "E" else 7
    if len(x1) < need:
        raise CLIError(f"only {len(x1)} SIFT matches between {img1} and {img2} (need at least {need})", code=1)
    t0 = time.perf_counter()
    try:
        if problem == "E":
            r = nefsac.estimate_essential(x1, x2, K1, K2, options=opts, quality=q, filter=flt, prior=pri)
        else:
            from ..data import image_size  # noqa: PLC0415
            r = nefsac.estimate_fundamental(x1, x2, options=opts, quality=q, image_size1=image_size(img1),
                                            image_size2=image_size(img2), filter=flt, prior=pri)
    except ValueError as e:
        raise CLIError(str(e)) from None
    est_ms = 1e3 * (time.perf_counter() - t0)
    R = t = None
    if r.success:
        if problem == "E":
            R, t = r.R, r.t
        elif K1 is not None:  # nefsac's own pose from F (native cheirality, no OpenCV)
            try:
                R, t, *_ = r.relative_pose(K1, K2)
            except ValueError as e:  # e.g. no inlier in front of both cameras: F is reported, no pose
                sys.stderr.write(f"nefsac pose: warning: no pose from F: {e}\n")
    shown = None
    if args.show and r.success:
        shown = _draw_matches(str(img1), str(img2), m.x1, m.x2, r.inliers, args.show, args.max_draw,
                              args.show_outliers, f"{r.num_inliers}/{len(x1)} inliers ({problem}, nefsac)")
    rot_deg = None
    if R is not None:
        rot_deg = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    usage = filter_usage(flt, opts, r.stats)
    payload = dict(image1=str(img1), image2=str(img2), problem=problem, success=r.success, reason=r.reason,
                   matches=len(x1), keypoints=[m.n_keypoints1, m.n_keypoints2], inliers=int(r.num_inliers),
                   inlier_mask=np.asarray(r.inliers, bool), x1=x1, x2=x2, filter=usage,
                   R=R, t=t, rotation_deg=rot_deg, K1=K1, K2=K2,
                   E=r.E if problem == "E" else None, F=r.F,
                   timings_ms=dict(matching=match_ms, estimation=est_ms,
                                   estimator_internal=1e3 * r.stats.get("seconds_total", 0.0)),
                   stats=r.stats, options={**{k: _option_json(v) for k, v in opts.to_dict().items()},
                                                 "filter": _option_json(flt), "filter_prior": _option_json(pri)},
                   show=str(shown) if shown else None)
    if args.json:
        print(_dump_json(payload))
    else:
        fmt = lambda M: "\n".join("  [" + "  ".join(f"{v: .6f}" for v in row) + "]" for row in np.atleast_2d(M))  # noqa
        print(f"images: {img1}  {img2}")
        print(f"matches: {len(x1)} (SIFT {m.n_keypoints1}/{m.n_keypoints2} keypoints, ratio {args.ratio:g}) "
              f"in {match_ms:.1f} ms")
        print(f"estimation ({problem}): {'ok' if r.success else 'FAILED'} ({r.reason}), "
              f"{r.num_inliers}/{len(x1)} inliers ({100.0 * r.num_inliers / max(1, len(x1)):.1f} %) "
              f"in {est_ms:.2f} ms")
        if problem == "F" and r.success:
            print("F =\n" + fmt(r.F))
        if R is not None:
            print("R =\n" + fmt(R))
            print("t = " + "[" + "  ".join(f"{v: .6f}" for v in t) + "]  (unit norm, x2 = R x1 + t)")
            print(f"rotation angle: {rot_deg:.3f} deg")
        st = r.stats
        keys = ("iterations", "models_evaluated", "samples_scored", "samples_network", "lo_runs", "sprt_rejections",
                "sampler", "inlier_ratio", "refine_threshold")
        print("stats: " + ", ".join(f"{k}={st[k]:.3f}" if isinstance(st.get(k), float) else f"{k}={st.get(k)}"
                                    for k in keys if k in st))
        if usage is not None:
            name = args.filter or _option_json(flt_name)
            if "filter_model" in st:
                name = f"{name} ({st['filter_model']})"
            print(f"filter: {name} "
                  + (f"used ({usage['batches']} ranked batches)" if usage["used"] else f"not used: {usage['reason']}"))
        stages = [(k[len('seconds_'):], 1e3 * v) for k, v in st.items() if k.startswith("seconds_") and v]
        if stages:
            print("time (ms): " + ", ".join(f"{k} {v:.2f}" for k, v in stages))
        if shown:
            print(f"wrote {shown}")
    if not r.success:
        if not args.json:
            sys.stderr.write(f"nefsac pose: error: no model found ({r.reason})\n")
        return 1
    return 0

