"""Synthetic two-view correspondences with known geometry (pure numpy).

Conventions (used across nefsac):
  * relative pose x2 = R x1 + t maps camera-1 coordinates to camera-2 coordinates;
  * E = [t]_x R, F = K2^-T E K1^-1, both returned with unit Frobenius norm;
  * camera frames are x right, y down, z forward; pixels are (u, v) with the image
    covering [0, width) x [0, height);
  * arrays are float64, points (n, 2) C-contiguous.

``make_pair`` produces inlier correspondences from a synthetic 3D structure seen by
two cameras (with Gaussian pixel noise), plus uniformly random outliers, and a
per-match "quality" score that behaves like a SIFT ratio test's 1 - ratio.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Optional, Tuple

import numpy as np

__all__ = [
    "SyntheticPair",
    "make_pair",
    "skew",
    "essential_from_pose",
    "fundamental_from_essential",
    "fundamental_from_pose",
    "sampson_error",
    "rotation_about_axis",
    "KITTI_K",
    "KITTI_IMAGE_SIZE",
]

KITTI_K = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])
KITTI_IMAGE_SIZE = (1226, 370)
KITTI_CAMERA_HEIGHT = 1.65

KINDS = ("generic", "driving", "photo")
DEGENERACIES = (None, "planar", "no_motion", "collinear", "coincident")


@dataclass
class SyntheticPair:
    x1: np.ndarray
    x2: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray
    quality: np.ndarray
    image_size1: Tuple[int, int]
    image_size2: Tuple[int, int]
    E: np.ndarray
    F: np.ndarray
    kind: str
    #: (n, 3) ground-truth 3D points in camera-1 coordinates (NaN rows for outliers),
    #: in the units of the generating translation (before t was normalised).
    points3d: Optional[np.ndarray] = None
    #: free-form metadata: seed, degenerate, baseline (metric norm of t), noise_px, ...
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.x1.shape[0])


# --------------------------------------------------------------------------- geometry helpers
def skew(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _unit_frobenius(M: np.ndarray) -> np.ndarray:
    nrm = np.linalg.norm(M)
    return M / nrm if nrm > 0 else M.copy()


def essential_from_pose(R, t) -> np.ndarray:
    """E = [t]_x R with unit Frobenius norm (zero matrix when t = 0)."""
    return _unit_frobenius(skew(t) @ np.asarray(R, dtype=np.float64))


def fundamental_from_essential(E, K1, K2) -> np.ndarray:
    """F = K2^-T E K1^-1 with unit Frobenius norm."""
    F = np.linalg.inv(np.asarray(K2, float)).T @ np.asarray(E, float) @ np.linalg.inv(np.asarray(K1, float))
    return _unit_frobenius(F)


def fundamental_from_pose(R, t, K1, K2) -> np.ndarray:
    return fundamental_from_essential(skew(t) @ np.asarray(R, float), K1, K2)


def sampson_error(F, x1, x2) -> np.ndarray:
    """Sampson distance (pixels, i.e. sqrt of the first-order squared error) of each match under F."""
    F = np.asarray(F, dtype=np.float64)
    x1 = np.asarray(x1, dtype=np.float64)
    x2 = np.asarray(x2, dtype=np.float64)
    h1 = np.column_stack([x1, np.ones(len(x1))])
    h2 = np.column_stack([x2, np.ones(len(x2))])
    Fx1 = h1 @ F.T
    Ftx2 = h2 @ F
    num = np.einsum("ij,ij->i", h2, Fx1)
    den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.abs(num) / np.sqrt(den)
    d[~np.isfinite(d)] = np.inf
    return d


def rotation_about_axis(axis, angle_rad: float) -> np.ndarray:
    """Rodrigues rotation matrix."""
    a = np.asarray(axis, dtype=np.float64).reshape(3)
    a = a / np.linalg.norm(a)
    Kx = skew(a)
    return np.eye(3) + np.sin(angle_rad) * Kx + (1.0 - np.cos(angle_rad)) * (Kx @ Kx)


def _rot_xyz(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """Rotation from small pitch (about x), yaw (about y), roll (about z), radians."""
    return (rotation_about_axis([0, 0, 1], roll) @ rotation_about_axis([1, 0, 0], pitch)
            @ rotation_about_axis([0, 1, 0], yaw))


def _random_rotation(rng, max_angle_rad: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return rotation_about_axis(axis, rng.uniform(0.0, max_angle_rad))


def _intrinsics(f: float, w: int, h: int, cx=None, cy=None) -> np.ndarray:
    cx = w / 2.0 if cx is None else cx
    cy = h / 2.0 if cy is None else cy
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def _project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    p = X @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return p[:, :2] / p[:, 2:3]


def _look_at(C: np.ndarray, target: np.ndarray, down=(0.0, 1.0, 0.0)) -> np.ndarray:
    """World-to-camera rotation of a camera at C looking at target, y axis along `down`."""
    z = target - C
    z = z / np.linalg.norm(z)
    x = np.cross(np.asarray(down, float), z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


# --------------------------------------------------------------------------- scene set-up
@dataclass
class _Scene:
    K1: np.ndarray
    K2: np.ndarray
    size1: Tuple[int, int]
    size2: Tuple[int, int]
    R: np.ndarray
    t: np.ndarray                           # metric (generating) translation
    sampler: Callable                       # (rng, m) -> (m, 3) candidate points in camera-1 frame
    plane: Tuple[np.ndarray, float]         # dominant plane n . X = d in camera-1 frame
    depth_range: Tuple[float, float]


def _ray_sampler(K1, size1, depth_range):
    Kinv = np.linalg.inv(K1)
    lo, hi = np.log(depth_range[0]), np.log(depth_range[1])

    def sample(rng, m):
        uv = np.column_stack([rng.uniform(0, size1[0], m), rng.uniform(0, size1[1], m), np.ones(m)])
        rays = uv @ Kinv.T
        z = np.exp(rng.uniform(lo, hi, m))
        return rays * z[:, None]

    return sample


def _mixture_sampler(parts):
    """parts: list of (weight, sampler)."""
    w = np.array([p[0] for p in parts], dtype=np.float64)
    w = w / w.sum()

    def sample(rng, m):
        counts = rng.multinomial(m, w)
        out = [s(rng, c) for c, (_, s) in zip(counts, parts) if c > 0]
        X = np.concatenate(out, axis=0)
        return X[rng.permutation(len(X))]

    return sample


def _plane_through(rng, K1, size1, depth_range, max_tilt_deg=50.0):
    """Random plane n . X = d in camera-1 frame crossing the optical axis at mid depth."""
    z0 = np.exp(rng.uniform(np.log(depth_range[0]) * 0.5 + np.log(depth_range[1]) * 0.5 - 0.3,
                            np.log(depth_range[0]) * 0.5 + np.log(depth_range[1]) * 0.5 + 0.3))
    tilt = np.deg2rad(rng.uniform(0, max_tilt_deg))
    az = rng.uniform(0, 2 * np.pi)
    n = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)])
    d = float(n @ np.array([0.0, 0.0, z0]))
    return n, d


def _plane_sampler(K1, size1, plane, depth_range):
    Kinv = np.linalg.inv(K1)
    n, d = plane

    def sample(rng, m):
        uv = np.column_stack([rng.uniform(0, size1[0], m), rng.uniform(0, size1[1], m), np.ones(m)])
        rays = uv @ Kinv.T
        den = rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = d / den
        X = rays * lam[:, None]
        ok = np.isfinite(lam) & (lam > 0) & (X[:, 2] >= depth_range[0]) & (X[:, 2] <= depth_range[1])
        X[~ok] = np.nan
        return X

    return sample


def _generic_scene(rng, kw):
    w, h = kw.get("image_size1") or (640, 480)
    w2, h2 = kw.get("image_size2") or (w, h)
    K1 = _intrinsics(rng.uniform(500, 800), w, h)
    K2 = _intrinsics(rng.uniform(500, 800), w2, h2)
    R = _random_rotation(rng, np.deg2rad(30.0))
    tdir = rng.normal(size=3)
    t = tdir / np.linalg.norm(tdir) * rng.uniform(0.5, 2.0)
    depth_range = (3.0, 15.0)
    return dict(K1=K1, K2=K2, size1=(w, h), size2=(w2, h2), R=R, t=t, depth_range=depth_range)


def _driving_motion(rng):
    yaw = np.deg2rad(rng.uniform(-4.0, 4.0))
    pitch = np.deg2rad(rng.normal(0.0, 0.3))
    roll = np.deg2rad(rng.normal(0.0, 0.2))
    R = _rot_xyz(pitch, yaw, roll)              # camera-1 -> camera-2 rotation
    s = rng.uniform(0.5, 3.0)
    # camera-2 centre in camera-1 frame: mostly forward, slight lateral drift consistent with yaw
    C = np.array([s * np.sin(yaw) * 0.5 + rng.normal(0, 0.02 * s), rng.normal(0, 0.01 * s), s])
    t = -R @ C
    return R, t


def _driving_sampler(K1, size1, depth_range):
    zmin, zmax = depth_range
    left, right = None, None

    def logz(rng, m):
        return np.exp(rng.uniform(np.log(zmin), np.log(zmax), m))

    def road(rng, m):
        z = logz(rng, m)
        x = rng.uniform(-1.0, 1.0, m) * (2.0 + 0.25 * z)
        return np.column_stack([x, np.full(m, KITTI_CAMERA_HEIGHT), z])

    def facades(rng, m):
        side = rng.choice([-1.0, 1.0], m)
        dist = np.where(side < 0, left, right)
        x = side * (dist + rng.uniform(0.0, 0.6, m))    # facades with some relief (windows, cars)
        y = rng.uniform(-6.0, KITTI_CAMERA_HEIGHT, m)
        z = logz(rng, m)
        return np.column_stack([x, y, z])

    def background(rng, m):
        z = rng.uniform(max(zmin, 0.6 * zmax), zmax, m)
        x = rng.uniform(-0.8, 0.8, m) * z
        y = rng.uniform(-0.3 * z, KITTI_CAMERA_HEIGHT, m)
        return np.column_stack([x, y, z])

    def make(rng):
        nonlocal left, right
        left, right = rng.uniform(4.0, 12.0), rng.uniform(4.0, 12.0)
        return _mixture_sampler([(0.35, road), (0.5, facades), (0.15, background)])

    return make


def _driving_scene(rng, kw):
    R, t = _driving_motion(rng)
    size = kw.get("image_size1") or KITTI_IMAGE_SIZE
    size2 = kw.get("image_size2") or size
    return dict(K1=KITTI_K.copy(), K2=KITTI_K.copy(), size1=tuple(size), size2=tuple(size2), R=R, t=t,
                depth_range=(3.0, 80.0))


def _photo_size(rng):
    u = rng.uniform()
    if u < 0.6:
        return (1024, 768)
    if u < 0.8:
        return (768, 1024)
    if u < 0.9:
        return (1024, 683)
    return (683, 1024)


def _photo_scene(rng, kw):
    """Two gravity-aligned tourists photographing a landmark facade (world y = down)."""
    size1 = tuple(kw.get("image_size1") or _photo_size(rng))
    size2 = tuple(kw.get("image_size2") or _photo_size(rng))
    K1 = _intrinsics(rng.uniform(0.8, 1.5) * size1[0], *size1,
                     cx=size1[0] / 2 + rng.normal(0, 3), cy=size1[1] / 2 + rng.normal(0, 3))
    K2 = _intrinsics(rng.uniform(0.8, 1.5) * size2[0], *size2,
                     cx=size2[0] / 2 + rng.normal(0, 3), cy=size2[1] / 2 + rng.normal(0, 3))
    D = float(np.exp(rng.uniform(np.log(20.0), np.log(300.0))))
    W = D * rng.uniform(0.4, 1.0)           # facade width
    H = W * rng.uniform(0.4, 0.9)           # facade height
    # facade plane: world z = 0, spanning x in [-W/2, W/2], y in [-H, 0] (ground at y = 0)
    centre = np.array([0.0, -0.45 * H, 0.0])
    a1 = rng.uniform(-0.5, 0.5)
    a2 = a1 + rng.choice([-1, 1]) * rng.uniform(np.deg2rad(5), np.deg2rad(35))
    eye_h = -rng.uniform(1.4, 1.8)

    def cam(a, dist):
        C = np.array([dist * np.sin(a), eye_h + rng.normal(0, 0.5), -dist * np.cos(a)])
        target = centre + rng.normal(0, 0.08, 3) * np.array([W, H, 0.0])
        Rw = _look_at(C, target)
        Rw = _rot_xyz(np.deg2rad(rng.normal(0, 2)), 0.0, np.deg2rad(rng.normal(0, 1.5))) @ Rw
        return Rw, C

    R1w, C1 = cam(a1, D * rng.uniform(0.8, 1.2))
    R2w, C2 = cam(a2, D * rng.uniform(0.8, 1.2))
    R = R2w @ R1w.T
    t = R2w @ (C1 - C2)

    def to_cam1(Xw):
        return (Xw - C1) @ R1w.T

    def facade(rng, m):
        x = rng.uniform(-W / 2, W / 2, m)
        y = rng.uniform(-H, 0.0, m)
        relief = rng.uniform(0.0, 0.04 * W, m) * (rng.uniform(size=m) < 0.5)   # columns, balconies
        return to_cam1(np.column_stack([x, y, -relief]))

    def side_wall(rng, m):
        side = rng.choice([-1.0, 1.0], m)
        z = rng.uniform(0.0, 0.5 * W, m)
        y = rng.uniform(-H, 0.0, m)
        return to_cam1(np.column_stack([side * W / 2, y, z]))

    def ground(rng, m):
        return to_cam1(np.column_stack([rng.uniform(-W, W, m), np.zeros(m), -rng.uniform(0.0, D, m)]))

    mid = 0.5 * (C1 + C2)

    def clutter(rng, m):
        # people, trees, lamp posts between the photographers and the landmark
        s = rng.uniform(0.1, 0.6, m)[:, None]
        base = mid[None, :] + s * (centre - mid)[None, :]
        Xw = base + rng.normal(0, 1.0, (m, 3)) * np.array([0.25 * W, 2.0, 0.1 * D])
        Xw[:, 1] = np.minimum(Xw[:, 1], 0.0)
        return to_cam1(Xw)

    sampler = _mixture_sampler([(0.6, facade), (0.1, side_wall), (0.1, ground), (0.2, clutter)])
    n_c = R1w @ np.array([0.0, 0.0, -1.0])
    d_c = float(n_c @ (np.zeros(3) - C1))     # plane n.X = d through world origin
    return dict(K1=K1, K2=K2, size1=size1, size2=size2, R=R, t=t, sampler=sampler,
                plane=(n_c, d_c), depth_range=(1.0, 3.0 * D))


# --------------------------------------------------------------------------- main generator
def _visible(X, scene, margin):
    """Mask of candidate points (camera-1 frame) visible in both images."""
    ok = np.all(np.isfinite(X), axis=1) & (X[:, 2] > 1e-3)
    X2 = X @ scene.R.T + scene.t
    ok &= X2[:, 2] > 1e-3
    p1 = _project(scene.K1, X)
    p2 = _project(scene.K2, X2)
    for p, (w, h) in ((p1, scene.size1), (p2, scene.size2)):
        ok &= (p[:, 0] >= margin) & (p[:, 0] < w - margin) & (p[:, 1] >= margin) & (p[:, 1] < h - margin)
    return ok


def _collect(rng, sampler, scene, m, margin, max_rounds=200):
    if m <= 0:
        return np.zeros((0, 3))
    got, total = [], 0
    batch = max(256, 4 * m)
    for _ in range(max_rounds):
        X = sampler(rng, batch)
        X = X[_visible(X, scene, margin)]
        got.append(X)
        total += len(X)
        if total >= m:
            return np.concatenate(got)[:m]
        batch = min(batch * 2, 200000)
    raise RuntimeError(
        f"make_pair: could only place {total} of {m} points visible in both images; "
        "the motion may leave no overlap between the two views")


def _adaptive_depth_range(rng, scene, margin):
    """Depth range (camera 1) where points are visible in both views, for imposed motions."""
    b = max(float(np.linalg.norm(scene.t)), 1e-3)
    probe = _ray_sampler(scene.K1, scene.size1, (0.3 * b, 3000.0 * b))(rng, 20000)
    vis = probe[_visible(probe, scene, margin)]
    if len(vis) < 20:
        return scene.depth_range
    lo, hi = np.quantile(vis[:, 2], [0.02, 0.98])
    # keep parallax meaningful: structure within ~40 baselines (points at infinity always overlap)
    hi = min(hi, max(40.0 * b, 3.0 * lo))
    return (float(lo), float(max(hi, 1.5 * lo)))


def make_pair(kind: str = "generic", n: int = 1000, inlier_ratio: float = 0.5, noise_px: float = 0.5,
              planar_fraction: float = 0.0, seed: int = 0, **kw) -> SyntheticPair:
    """Generate a synthetic correspondence set.

    kind: "generic" | "driving" | "photo".
    Keyword options:
      R, t, K1, K2: impose a real motion / intrinsics (t in any units; its norm sets the baseline
        relative to the kind's depth range unless ``baseline`` is given);
      baseline: rescale t to this norm (scene units: metres for driving/generic);
      image_size1, image_size2: (width, height); inferred as 2 * principal point when K is imposed;
      depth_range: (zmin, zmax) depth of the structure in camera 1;
      degenerate: None | "planar" | "no_motion" | "collinear" | "coincident";
      outlier_quality / inlier_quality: Beta (a, b) parameters of the quality score.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; expected one of {KINDS}")
    degenerate = kw.get("degenerate")
    if degenerate not in DEGENERACIES:
        raise ValueError(f"unknown degenerate {degenerate!r}; expected one of {DEGENERACIES}")
    if not 0.0 <= inlier_ratio <= 1.0:
        raise ValueError("inlier_ratio must be in [0, 1]")
    if not 0.0 <= planar_fraction <= 1.0:
        raise ValueError("planar_fraction must be in [0, 1]")
    n = int(n)
    rng = np.random.default_rng(seed)

    K1_in, K2_in = kw.get("K1"), kw.get("K2")
    for key, K in (("image_size1", K1_in), ("image_size2", K2_in if K2_in is not None else K1_in)):
        if K is not None and kw.get(key) is None:
            K = np.asarray(K, float)
            w, h = int(round(2 * K[0, 2])), int(round(2 * K[1, 2]))
            kw[key] = (w + (w % 2), h + (h % 2))      # (319.5, 239.5) -> 640 x 480
    if kw.get("image_size2") is None and kw.get("image_size1") is not None and K2_in is None:
        kw["image_size2"] = kw["image_size1"]

    base = {"generic": _generic_scene, "driving": _driving_scene, "photo": _photo_scene}[kind](rng, kw)
    imposed_pose = kw.get("R") is not None or kw.get("t") is not None
    if K1_in is not None:
        base["K1"] = np.asarray(K1_in, float).copy()
        base["K2"] = np.asarray(K2_in if K2_in is not None else K1_in, float).copy()
    elif K2_in is not None:
        base["K2"] = np.asarray(K2_in, float).copy()
    if kw.get("R") is not None:
        base["R"] = np.asarray(kw["R"], float).reshape(3, 3).copy()
    if kw.get("t") is not None:
        base["t"] = np.asarray(kw["t"], float).reshape(3).copy()
    if kw.get("baseline") is not None and np.linalg.norm(base["t"]) > 0:
        base["t"] = base["t"] / np.linalg.norm(base["t"]) * float(kw["baseline"])
    if degenerate == "no_motion":
        base["t"] = np.zeros(3)
    if kw.get("depth_range") is not None:
        base["depth_range"] = tuple(float(v) for v in kw["depth_range"])

    size1 = tuple(int(v) for v in base["size1"])
    size2 = tuple(int(v) for v in base["size2"])
    scene = _Scene(K1=base["K1"], K2=base["K2"], size1=size1, size2=size2, R=base["R"], t=base["t"],
                   sampler=None, plane=None, depth_range=base["depth_range"])
    margin = max(1.0, 3.0 * noise_px)

    # structure sampler and dominant plane in camera-1 frame
    if kind == "photo" and not imposed_pose and kw.get("K1") is None and kw.get("depth_range") is None:
        scene.sampler, scene.plane = base["sampler"], base["plane"]
    else:
        if imposed_pose and kw.get("depth_range") is None and kw.get("baseline") is None:
            # check that the kind's nominal depths see overlap under the imposed motion, else adapt
            probe = _ray_sampler(scene.K1, size1, scene.depth_range)(rng, 4000)
            if _visible(probe, scene, margin).mean() < 0.02:
                scene.depth_range = _adaptive_depth_range(rng, scene, margin)
        if kind == "driving":
            scene.sampler = _driving_sampler(scene.K1, size1, scene.depth_range)(rng)
            scene.plane = (np.array([0.0, 1.0, 0.0]), KITTI_CAMERA_HEIGHT)
        elif kind == "photo":
            zlo, zhi = scene.depth_range
            zf = float(np.exp(rng.uniform(np.log(zlo) * 0.3 + np.log(zhi) * 0.7 - 0.2,
                                          np.log(zlo) * 0.3 + np.log(zhi) * 0.7 + 0.2)))
            tilt = np.deg2rad(rng.uniform(0, 35))
            n_f = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])
            scene.plane = (n_f, float(n_f @ np.array([0.0, 0.0, zf])))
            facade = _plane_sampler(scene.K1, size1, scene.plane, (zlo, zhi))
            clutter = _ray_sampler(scene.K1, size1, (zlo, max(zlo * 1.01, 0.6 * zf)))
            scene.sampler = _mixture_sampler([(0.7, facade), (0.3, clutter)])
        else:
            scene.sampler = _ray_sampler(scene.K1, size1, scene.depth_range)
            scene.plane = _plane_through(rng, scene.K1, size1, scene.depth_range)

    n_in = int(round(n * inlier_ratio))
    n_out = n - n_in
    n_plane = n_in if degenerate == "planar" else int(round(n_in * planar_fraction))

    if degenerate == "collinear":
        ends = _collect(rng, scene.sampler, scene, 2, margin)
        s = rng.uniform(0.0, 1.0, n_in)[:, None]
        X = ends[0][None, :] * (1 - s) + ends[1][None, :] * s
    elif degenerate == "coincident":
        anchor = _collect(rng, scene.sampler, scene, 1, margin)[0]
        ray = anchor / anchor[2]
        zlo, zhi = scene.depth_range

        def along_ray(rng_, m):
            return ray[None, :] * np.exp(rng_.uniform(np.log(zlo), np.log(zhi), m))[:, None]

        X = _collect(rng, along_ray, scene, n_in, margin) if n_in > 0 else np.zeros((0, 3))
    else:
        plane_s = _plane_sampler(scene.K1, size1, scene.plane, (1e-6, scene.depth_range[1]))
        Xp = _collect(rng, plane_s, scene, n_plane, margin)
        Xs = _collect(rng, scene.sampler, scene, n_in - n_plane, margin)
        X = np.concatenate([Xp, Xs], axis=0)

    X2 = X @ scene.R.T + scene.t
    p1 = _project(scene.K1, X) if n_in else np.zeros((0, 2))
    p2 = _project(scene.K2, X2) if n_in else np.zeros((0, 2))
    if degenerate != "coincident":
        p1 = p1 + rng.normal(0.0, noise_px, p1.shape)
    p2 = p2 + rng.normal(0.0, noise_px, p2.shape)

    o1 = np.column_stack([rng.uniform(0, size1[0], n_out), rng.uniform(0, size1[1], n_out)])
    o2 = np.column_stack([rng.uniform(0, size2[0], n_out), rng.uniform(0, size2[1], n_out)])
    if degenerate == "coincident":
        c = _project(scene.K1, X[:1])[0] if n_in else o1[0] if n_out else np.zeros(2)
        p1[:] = c
        o1[:] = c

    x1 = np.concatenate([p1, o1], axis=0)
    x2 = np.concatenate([p2, o2], axis=0)
    eps = 1e-6
    for x, (w, h) in ((x1, size1), (x2, size2)):
        np.clip(x[:, 0], 0.0, w - eps, out=x[:, 0])
        np.clip(x[:, 1], 0.0, h - eps, out=x[:, 1])
    inl = np.concatenate([np.ones(n_in, bool), np.zeros(n_out, bool)])
    qa, qb = kw.get("inlier_quality", (4.0, 2.5))
    oa, ob = kw.get("outlier_quality", (1.3, 5.0))
    quality = np.concatenate([rng.beta(qa, qb, n_in), rng.beta(oa, ob, n_out)])
    pts3d = np.concatenate([X, np.full((n_out, 3), np.nan)], axis=0)

    perm = rng.permutation(n)
    x1 = np.ascontiguousarray(x1[perm], dtype=np.float64)
    x2 = np.ascontiguousarray(x2[perm], dtype=np.float64)

    baseline = float(np.linalg.norm(scene.t))
    t_unit = scene.t / baseline if baseline > 0 else np.zeros(3)
    E = essential_from_pose(scene.R, t_unit)
    F = fundamental_from_essential(E, scene.K1, scene.K2)
    meta = dict(seed=seed, degenerate=degenerate, baseline=baseline, noise_px=noise_px,
                planar_fraction=1.0 if degenerate == "planar" else planar_fraction,
                n_plane=n_plane, depth_range=tuple(scene.depth_range),
                plane=(scene.plane[0].copy(), float(scene.plane[1])) if scene.plane is not None else None)
    return SyntheticPair(
        x1=x1, x2=x2, K1=scene.K1.copy(), K2=scene.K2.copy(), R=scene.R.copy(), t=t_unit,
        inliers=np.ascontiguousarray(inl[perm]), quality=np.ascontiguousarray(quality[perm], dtype=np.float64),
        image_size1=size1, image_size2=size2, E=E, F=F, kind=kind,
        points3d=np.ascontiguousarray(pts3d[perm]), meta=meta)


def make_structured_pair(kind: str = "photo", n: int = 1000, inlier_ratio: float = 0.3,
                         structured_fraction: float = 0.5, clusters: Optional[int] = None,
                         wrong_angle_deg: Optional[float] = None, noise_px: float = 0.5, seed: int = 0,
                         **kw) -> SyntheticPair:
    """A pair whose outliers include clusters of wrong matches that agree with one wrong motion.

    Repetitive facades, windows and road markings match to the wrong copy of a pattern: the wrong matches are
    consistent among themselves, so they support a wrong epipolar geometry as strongly as true inliers support
    the right one. ``structured_fraction`` of the outliers of :func:`make_pair` are replaced by 1-3 compact
    clusters (``clusters``) of points seen in image 1 at the scene's depths and projected into image 2 through a
    wrong motion: the true rotation turned by a few degrees and the translation direction turned by
    ``wrong_angle_deg`` (random in [20, 60] by default). They get inlier-like match quality, as repeated
    patterns pass the ratio test often enough to matter. ``meta['structured']`` flags them; ``inliers`` stays
    the true inliers. Other keywords go to :func:`make_pair`.
    """
    if not 0.0 <= structured_fraction <= 1.0:
        raise ValueError("structured_fraction must be in [0, 1]")
    p = make_pair(kind=kind, n=n, inlier_ratio=inlier_ratio, noise_px=noise_px, seed=seed, **kw)
    rng = np.random.default_rng([int(seed), 7919])
    out_idx = np.flatnonzero(~p.inliers)
    m = int(round(len(out_idx) * structured_fraction))
    structured = np.zeros(p.n, bool)
    if m == 0 or p.points3d is None or not np.any(p.inliers):
        p.meta["structured"] = structured
        return p
    out_idx = rng.permutation(out_idx)[:m]
    angle = np.deg2rad(rng.uniform(20.0, 60.0) if wrong_angle_deg is None else float(wrong_angle_deg))
    axis = np.cross(p.t, rng.normal(size=3))
    t_wrong = rotation_about_axis(axis, angle) @ p.t if np.linalg.norm(p.t) > 0 else rng.normal(size=3)
    t_wrong = t_wrong / np.linalg.norm(t_wrong) * max(p.meta.get("baseline", 1.0), 1e-9)
    R_wrong = _random_rotation(rng, np.deg2rad(5.0)) @ p.R
    depths = p.points3d[p.inliers, 2]
    depths = depths[np.isfinite(depths) & (depths > 0)]
    (w1, h1), (w2, h2) = p.image_size1, p.image_size2
    k = int(clusters) if clusters is not None else int(rng.integers(1, 4))
    sizes = np.full(k, m // k)
    sizes[: m % k] += 1
    K1inv = np.linalg.inv(p.K1)
    x1s, x2s = [], []
    for c in range(k):
        got1, got2 = np.zeros((0, 2)), np.zeros((0, 2))
        for _ in range(50):
            if len(got1) >= sizes[c]:
                break
            centre = rng.uniform([0.15 * w1, 0.15 * h1], [0.85 * w1, 0.85 * h1])
            radius = rng.uniform(0.06, 0.15) * w1
            z = rng.choice(depths) * np.exp(rng.normal(0.0, 0.1))     # one facade: about one depth
            u = centre + rng.uniform(-radius, radius, (4 * sizes[c], 2))
            ok1 = (u[:, 0] >= 0) & (u[:, 0] < w1) & (u[:, 1] >= 0) & (u[:, 1] < h1)
            X = np.column_stack([u, np.ones(len(u))]) @ K1inv.T * (z * np.exp(rng.normal(0, 0.03, len(u))))[:, None]
            X2 = X @ R_wrong.T + t_wrong
            v = _project(p.K2, X2) + rng.normal(0.0, noise_px, (len(u), 2))
            ok = ok1 & (X2[:, 2] > 0) & (v[:, 0] >= 0) & (v[:, 0] < w2) & (v[:, 1] >= 0) & (v[:, 1] < h2)
            got1 = np.concatenate([got1, u[ok]])[: sizes[c]]
            got2 = np.concatenate([got2, v[ok]])[: sizes[c]]
        x1s.append(got1)
        x2s.append(got2)
    x1c, x2c = np.concatenate(x1s), np.concatenate(x2s)
    idx = out_idx[: len(x1c)]
    x1, x2, q = p.x1.copy(), p.x2.copy(), p.quality.copy()
    x1[idx], x2[idx] = x1c, x2c
    qa, qb = kw.get("inlier_quality", (4.0, 2.5))
    q[idx] = rng.beta(qa, qb, len(idx))
    structured[idx] = True
    meta = dict(p.meta, structured=structured, wrong_R=R_wrong, wrong_t=t_wrong / np.linalg.norm(t_wrong))
    return dataclasses.replace(p, x1=np.ascontiguousarray(x1), x2=np.ascontiguousarray(x2),
                               quality=np.ascontiguousarray(q), meta=meta)
