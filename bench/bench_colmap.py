"""A real client: pycolmap's verification vs nefsac's on the same COLMAP databases, then pycolmap's mapper.

    bench/bench_colmap.py [--sets fountain,herzjesu,kitti06] [--max-image-size 1600] [--max-features 4000]
        [--threads 2] [--repeats 3] [--mappers incremental[,global]] [--work DIR] [--out FILE]

Per set: SIFT features (pycolmap.extract_features, PINHOLE cameras with the known intrinsics, so both verifiers
take the calibrated path) and raw matches (match_exhaustive, or match_sequential for KITTI, with
``skip_geometric_verification``) written once into a base database. Then, interleaved ``--repeats`` times on
fresh copies: ``pycolmap.verify_matches`` on one copy and ``nefsac.colmap.verify_database`` on another, at the
same thread count (wall time of the verification alone). On the last copies ``pycolmap.incremental_mapping``
runs; the table gives registered images, 3D points, mean reprojection error and the relative-pose AUC@5/10
(max of the rotation and translation-direction errors, degrees) over all image pairs against the ground truth,
a pair with an unregistered image counting as a failure (error = inf). ``--mappers incremental,global`` also runs
``pycolmap.global_mapping`` (GLOMAP: rotation averaging and global positioning) on the same databases, one row
per verifier and mapper.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sqlite3
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

import pycolmap  # noqa: E402

from nefsac import colmap  # noqa: E402
from nefsac.eval.metrics import pose_auc, pose_error_deg  # noqa: E402

SHARED = Path(os.environ.get("NEFSAC_SHARED", REPO.parent / "shared")) / "data"
if not SHARED.exists():
    SHARED = Path("/work/shared/data")


def strecha(scene: str):
    root = SHARED / "strecha" / scene
    names = sorted(p.name for p in (root / "images").glob("*.jpg"))
    poses = {}
    for n in names:
        v = np.loadtxt(root / "gt_dense_cameras" / f"{n}.camera", max_rows=8)
        K, R_c2w, C = v[0:3], v[4:7], v[7]
        poses[n] = (R_c2w.T, -R_c2w.T @ C)  # cam_from_world
    return root / "images", names, K, poses, "exhaustive"


def kitti06():
    from nefsac.data.kitti import read_calib, read_poses
    root = SHARED / "kitti" / "sequences" / "06"
    names = sorted(p.name for p in (root / "image_0").glob("*.png"))
    K = read_calib(root / "calib.txt")[0]
    T = read_poses(SHARED / "kitti" / "poses" / "06.txt")
    poses = {}
    for i, n in enumerate(names):
        Tw = np.asarray(T[i]).reshape(-1, 4)[:3]
        R, c = Tw[:, :3], Tw[:, 3]
        poses[n] = (R.T, -R.T @ c)
    return root / "image_0", names, K, poses, "sequential"


SETS = {"fountain": lambda: strecha("fountain-P11"), "herzjesu": lambda: strecha("Herz-Jesus-P8"), "kitti06": kitti06}
# The mapper's initial pair on a driving sequence: forward motion and small triangulation angles (its defaults,
# 0.95 and 16 degrees, find no initial pair on KITTI's sequential pairs), the same for both verifiers.
MAPPER = {"kitti06": {"init_max_forward_motion": 1.0, "init_min_tri_angle": 4.0}}


def build_base(db: Path, image_dir: Path, names, K, pairing: str, args) -> None:
    if db.exists():
        return
    tmp = db.with_suffix(".tmp.db")
    if tmp.exists():
        tmp.unlink()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"
    ext = pycolmap.FeatureExtractionOptions()
    ext.max_image_size = args.max_image_size
    ext.sift.max_num_features = args.max_features
    ext.num_threads = args.threads
    pycolmap.extract_features(str(tmp), str(image_dir), image_names=list(names), camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=ext, device=pycolmap.Device.cpu)
    mo = pycolmap.FeatureMatchingOptions()
    mo.skip_geometric_verification = True
    mo.num_threads = args.threads
    mo.use_gpu = False
    if pairing == "exhaustive":
        pycolmap.match_exhaustive(str(tmp), matching_options=mo, device=pycolmap.Device.cpu)
    else:
        po = pycolmap.SequentialPairingOptions()
        po.overlap = args.overlap
        po.quadratic_overlap = False
        pycolmap.match_sequential(str(tmp), matching_options=mo, pairing_options=po, device=pycolmap.Device.cpu)
    con = sqlite3.connect(tmp)
    n_tvg = con.execute("SELECT COUNT(*) FROM two_view_geometries").fetchone()[0]
    con.close()
    if n_tvg:
        raise SystemExit(f"{tmp}: the matcher wrote {n_tvg} verified pairs (skip_geometric_verification ignored?)")
    tmp.rename(db)


def pairs_file(db: Path, out: Path) -> int:
    con = sqlite3.connect(db)
    names = dict(con.execute("SELECT image_id, name FROM images"))
    lines = []
    for (pid,) in con.execute("SELECT pair_id FROM matches WHERE rows > 0 ORDER BY pair_id"):
        a, b = colmap.images_from_pair_id(pid)
        lines.append(f"{names[a]} {names[b]}")
    con.close()
    out.write_text("\n".join(lines) + "\n")
    return len(lines)


def run_pycolmap(db: Path, pairs: Path, threads: int) -> float:
    o = pycolmap.TwoViewGeometryOptions()
    o.ransac.num_threads = 1
    t0 = time.perf_counter()
    pycolmap.verify_matches(str(db), str(pairs), options=o)
    return time.perf_counter() - t0


def run_nefsac(db: Path, threads: int, filt) -> float:
    t0 = time.perf_counter()
    colmap.verify_database(db, options=colmap.VerifyOptions(filter=filt), threads=threads, progress=False)
    return time.perf_counter() - t0


MAPPERS = ("incremental", "global")


def mapping(db: Path, image_dir: Path, out: Path, names, gt, threads: int, mapper=None, kind: str = "incremental"):
    """pycolmap's incremental (``mapper``: IncrementalMapperOptions overrides) or global mapper on ``db``."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    if kind == "global":
        opts = pycolmap.GlobalPipelineOptions()
        opts.num_threads = threads
        opts.random_seed = 0
        run = pycolmap.global_mapping
    else:
        opts = pycolmap.IncrementalPipelineOptions()
        opts.num_threads = threads
        opts.random_seed = 0
        for k, v in (mapper or {}).items():
            setattr(opts.mapper, k, v)
        run = pycolmap.incremental_mapping
    t0 = time.perf_counter()
    recs = run(str(db), str(image_dir), str(out), options=opts)
    secs = time.perf_counter() - t0
    if not recs:
        return dict(reg=0, points=0, reproj=float("nan"), auc5=0.0, auc10=0.0, models=0, map_s=secs)
    rec = max(recs.values(), key=lambda r: r.num_reg_images())
    est = {}
    for img in rec.images.values():
        if img.has_pose:
            P = img.cam_from_world()
            est[img.name] = (P.rotation.matrix(), np.asarray(P.translation))
    errs = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            a, b = names[i], names[j]
            Ra, ta = gt[a]
            Rb, tb = gt[b]
            R_gt = Rb @ Ra.T
            t_gt = tb - R_gt @ ta
            if a in est and b in est:
                (Ea, ea), (Eb, eb) = est[a], est[b]
                R = Eb @ Ea.T
                errs.append(pose_error_deg(R, eb - R @ ea, R_gt, t_gt))
            else:
                errs.append(float("inf"))
    auc = pose_auc(errs, (5, 10))
    return dict(reg=rec.num_reg_images(), points=rec.num_points3D(), reproj=rec.compute_mean_reprojection_error(),
                auc5=100 * auc[0], auc10=100 * auc[1], models=len(recs), map_s=secs)


def configs(db: Path):
    con = sqlite3.connect(db)
    out = dict(con.execute("SELECT config, COUNT(*) FROM two_view_geometries GROUP BY config"))
    inl = con.execute("SELECT SUM(rows) FROM two_view_geometries").fetchone()[0] or 0
    con.close()
    names = {v: k for k, v in colmap.CONFIGURATIONS.items()}
    return ", ".join(f"{names.get(k, k).lower()} {v}" for k, v in sorted(out.items())), int(inl)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", default="fountain,herzjesu,kitti06")
    ap.add_argument("--max-image-size", type=int, default=1600)
    ap.add_argument("--max-features", type=int, default=4000)
    ap.add_argument("--overlap", type=int, default=5, help="KITTI: sequential pairs up to this frame gap")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--filter", default="photo", help="nefsac's filter ('none': off)")
    ap.add_argument("--mappers", default="incremental", help="pycolmap mappers run on each verified database, "
                    "comma-separated: incremental, global (pycolmap.global_mapping)")
    ap.add_argument("--work", default=str(Path(os.environ.get("TMPDIR", "/tmp")) / "nefsac_bench_colmap"))
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    sets = [s for s in args.sets.split(",") if s]
    mappers = [m for m in args.mappers.split(",") if m]
    bad = [m for m in mappers if m not in MAPPERS]
    if bad or not mappers:
        ap.error(f"--mappers: expected some of {', '.join(MAPPERS)}, got {args.mappers!r}")
    if "global" in mappers and not hasattr(pycolmap, "global_mapping"):
        ap.error(f"--mappers global: pycolmap {pycolmap.__version__} has no global_mapping")
    filt = None if args.filter.lower() == "none" else args.filter
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for s in sets:
        image_dir, names, K, gt, pairing = SETS[s]()
        base = work / f"{s}_{args.max_image_size}_{args.max_features}.db"
        t0 = time.perf_counter()
        build_base(base, image_dir, names, K, pairing, args)
        print(f"[{s}] base database ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
        pf = work / f"{s}_pairs.txt"
        n_pairs = pairs_file(base, pf)
        times = {"pycolmap": [], "nefsac": []}
        for r in range(args.repeats):
            order = ("pycolmap", "nefsac") if r % 2 == 0 else ("nefsac", "pycolmap")
            for who in order:
                db = work / f"{s}_{who}.db"
                shutil.copy(base, db)
                times[who].append(run_pycolmap(db, pf, args.threads) if who == "pycolmap"
                                  else run_nefsac(db, args.threads, filt))
        ratios = [n / p for n, p in zip(times["nefsac"], times["pycolmap"])]
        for who in ("pycolmap", "nefsac"):
            db = work / f"{s}_{who}.db"
            cfg, inl = configs(db)
            for kind in mappers:
                m = mapping(db, image_dir, work / f"{s}_{who}_{kind}_sparse", names, gt, args.threads,
                            MAPPER.get(s), kind=kind)
                rows.append(dict(set=s, who=who, mapper=kind, images=len(names), pairs=n_pairs,
                                 secs=statistics.median(times[who]), ratio=statistics.median(ratios), cfg=cfg,
                                 inliers=inl, **m))
                print(f"[{s}] {who} {kind}: {rows[-1]}", file=sys.stderr)
    out = Path(args.out) if args.out else REPO / "bench" / "results" / f"colmap_verify_{'_'.join(sets)}_2026-12-24.md"
    lines = [
        f"# COLMAP two-view verification: pycolmap {pycolmap.__version__} vs nefsac, then pycolmap's "
        + " and ".join(mappers) + " mapper" + ("s" if len(mappers) > 1 else ""),
        "",
        f"`bench/bench_colmap.py --sets {','.join(sets)} --max-image-size {args.max_image_size} --max-features "
        f"{args.max_features} --threads {args.threads} --repeats {args.repeats} --filter {args.filter}"
        + (f" --mappers {','.join(mappers)}" if mappers != ["incremental"] else "") + "` on this "
        f"{os.cpu_count()}-core machine (shared with other jobs: times are medians of A/B-interleaved runs, "
        f"compare the ratio). Images downscaled to {args.max_image_size} px on the long side for SIFT "
        f"(keypoints in full-resolution pixels), at most {args.max_features} features each; PINHOLE cameras with the "
        f"known intrinsics (prior focal length: both verifiers take the calibrated path); exhaustive pairs (Strecha), "
        f"sequential pairs up to gap {args.overlap} (KITTI 06, first {len(SETS['kitti06']()[1]) if 'kitti06' in sets else 51} frames). "
        "Both at their defaults: threshold 4 px, min 15 inliers, E/F ratio 0.95, H/E ratio 0.8. The mapper at its "
        "defaults but on KITTI " + ", ".join(f"{k} = {v}" for k, v in MAPPER["kitti06"].items()) + " (its "
        "defaults find no initial pair in forward motion)"
        + ("; the global mapper (pycolmap.global_mapping, GLOMAP) at its defaults." if "global" in mappers else "."),
        "",
        "AUC@5/10: relative pose of every image pair from the reconstruction vs the ground truth, max(rotation, "
        "translation direction) error in degrees; a pair with an unregistered image is a failure.",
        "",
        "| set | verifier | mapper | pairs | verify s | nefsac / pycolmap time | configurations | inlier matches | "
        "registered | 3D points | reproj px | AUC@5 | AUC@10 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['set']} | {r['who']} | {r['mapper']} | {r['pairs']} | {r['secs']:.3f} | "
                     f"{r['ratio']:.3f} | {r['cfg']} | {r['inliers']} | {r['reg']}/{r['images']} | {r['points']} | "
                     f"{r['reproj']:.3f} | {r['auc5']:.2f} | {r['auc10']:.2f} |")
    out.write_text("\n".join(lines) + "\n")
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
