#!/usr/bin/env python3
"""OpenCV reference data for microfid-camera and microfid-pose.

Run by hand (never by CI), through the documented driver, from the repository root (see
docs/opencv-parity.md):

    .venv-opencv/bin/python tools/opencv_reference.py pose

Writes testdata/opencv/pose/*.json. Every input (cameras, poses, points, noise) is generated
here with a fixed seed and saved next to OpenCV's outputs, so the Rust tests need neither
Python nor OpenCV. Matrices are stored row-major as nested lists.

Homography: cv2.findHomography(method=0) on more than 4 points always runs its LM refinement
(modules/calib3d/src/fundam.cpp: the kernel, then createLMSolver(..., 10)); OpenCV exposes no
unrefined least-squares homography. Two numpy references of the unrefined solution are
therefore stored next to findHomography's output:

* "dlt_opencv_kernel": a numpy restatement of OpenCV's kernel (HomographyEstimatorCallback::
  runKernel: float32 inputs; per-axis normalisation by the centroid and the mean absolute
  deviation; eigenvector of LᵀL with the smallest eigenvalue; denormalised; H[2,2] = 1). The
  script checks it against findHomography where the LM cannot move it (4 points, and the
  exactly consistent cases below).
* "dlt_hartley": the textbook normalised DLT that microfid_pose::homography_dlt computes
  (isotropic Hartley normalisation: centroid, mean distance √2; right singular vector of the
  2N x 9 system for the smallest singular value; H[2,2] = 1).

The algebraic least-squares minimiser depends on the normalisation, so on inconsistent data
the two differ (by up to 1e-2 relative with 0.5 px noise). The "exact" cases have projective
data that is exactly representable in float32 (every w = h31 x + h32 y + 1 is a power of two),
so all three coincide with the true homography up to rounding.
"""

import json
import os

import cv2
import numpy as np

SEED = 20261212
OUT = os.path.join(os.path.dirname(__file__), "..", "..", "testdata", "opencv", "pose")
rng = np.random.default_rng(SEED)


def dump(name, payload):
    payload = {"opencv_version": cv2.__version__, "seed": SEED, **payload}
    path = os.path.join(OUT, name)
    with open(path, "w") as f:
        json.dump(payload, f, indent=1)
    print("wrote", os.path.normpath(path))


def random_camera(distorted=True):
    fx = rng.uniform(800, 4000)
    k = np.array([[fx, 0, rng.uniform(300, 700)], [0, fx * rng.uniform(0.97, 1.03), rng.uniform(200, 500)], [0, 0, 1.0]])
    if distorted:
        d = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1), rng.uniform(-0.005, 0.005),
                      rng.uniform(-0.005, 0.005), rng.uniform(-0.05, 0.05)])
    else:
        d = np.zeros(5)
    return k, d


def cam_json(k, d):
    return {"camera_matrix": k.tolist(), "dist_coeffs": d.tolist()}


def facing_rvec(tilt_deg):
    """A rotation that makes a z = 0 plane face the camera (its +Z towards the camera), tilted."""
    face = cv2.Rodrigues(np.array([np.pi, 0, 0]))[0]
    spin = cv2.Rodrigues(np.array([0, 0, rng.uniform(-np.pi, np.pi)]))[0]
    a = rng.uniform(0, 2 * np.pi)
    tilt = cv2.Rodrigues(np.array([np.cos(a), np.sin(a), 0]) * np.radians(tilt_deg))[0]
    return cv2.Rodrigues(tilt @ face @ spin)[0].ravel()


def opencv_kernel(src, dst):
    """numpy restatement of OpenCV's findHomography kernel (see the module docs)."""
    big_m = src.astype(np.float32).astype(np.float64)
    m = dst.astype(np.float32).astype(np.float64)
    n = len(big_m)
    c_big, c_small = big_m.mean(axis=0), m.mean(axis=0)
    s_big = n / np.abs(big_m - c_big).sum(axis=0)
    s_small = n / np.abs(m - c_small).sum(axis=0)
    xs, xd = (big_m - c_big) * s_big, (m - c_small) * s_small
    rows = []
    for (x_, y_), (u, v) in zip(xs, xd):
        rows.append([x_, y_, 1, 0, 0, 0, -u * x_, -u * y_, -u])
        rows.append([0, 0, 0, x_, y_, 1, -v * x_, -v * y_, -v])
    big_l = np.array(rows)
    _, vecs = np.linalg.eigh(big_l.T @ big_l)
    h0 = vecs[:, 0].reshape(3, 3)
    inv_norm = np.array([[1 / s_small[0], 0, c_small[0]], [0, 1 / s_small[1], c_small[1]], [0, 0, 1]])
    norm2 = np.array([[s_big[0], 0, -c_big[0] * s_big[0]], [0, s_big[1], -c_big[1] * s_big[1]], [0, 0, 1]])
    h = inv_norm @ h0 @ norm2
    return h / h[2, 2]


def hartley_dlt(src, dst):
    """The isotropic Hartley-normalised DLT (what microfid_pose::homography_dlt computes)."""
    def norm(p):
        c = p.mean(axis=0)
        s = np.sqrt(2.0) / np.linalg.norm(p - c, axis=1).mean()
        return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]]), (p - c) * s
    t_src, ps = norm(src)
    t_dst, pd = norm(dst)
    rows = []
    for (x, y), (u, v) in zip(ps, pd):
        rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, vt = np.linalg.svd(np.array(rows))
    h = np.linalg.inv(t_dst) @ vt[-1].reshape(3, 3) @ t_src
    return h / h[2, 2]


def rel_diff(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def exact_case(erng, n):
    """n points with float32-exact projective images: w = 1 + (p x + q y) / 16 is a power of 2."""
    p, q = erng.choice([-3, -2, -1, 1, 2, 3], 2)
    h = np.array([[erng.integers(20, 60) / 4, erng.integers(-12, 12) / 4, float(erng.integers(100, 500))],
                  [erng.integers(-12, 12) / 4, erng.integers(20, 60) / 4, float(erng.integers(100, 500))],
                  [p / 16, q / 16, 1.0]])
    grid = [(x, y) for x in range(-12, 25) for y in range(-12, 25)]
    ok = [g for g in grid if (1 + (p * g[0] + q * g[1]) / 16) in (0.25, 0.5, 1.0, 2.0, 4.0)]
    src = np.array([ok[i] for i in erng.choice(len(ok), n, replace=False)], float)
    hom = (h @ np.column_stack([src, np.ones(n)]).T).T
    dst = hom[:, :2] / hom[:, 2:]
    assert np.array_equal(dst.astype(np.float32).astype(np.float64), dst), "not float32-exact"
    assert np.linalg.matrix_rank(np.column_stack([src, np.ones(n)])) == 3
    return h, src, dst


def homographies():
    cases = []
    for n, noise in [(4, 0.0)] * 4 + [(20, 0.0)] * 3 + [(20, 0.5)] * 3:
        h = np.array([[rng.uniform(5, 15), rng.uniform(-3, 3), rng.uniform(100, 500)],
                      [rng.uniform(-3, 3), rng.uniform(5, 15), rng.uniform(100, 500)],
                      [rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 1.0]])
        if n == 4:
            src = np.array([[0, 0], [6, 0], [6, 6], [0, 6]], float) + rng.uniform(-0.5, 0.5, (4, 2))
        else:
            src = rng.uniform(0, 6, (n, 2))
        dst = cv2.perspectiveTransform(src.reshape(-1, 1, 2), h).reshape(-1, 2)
        dst = dst + rng.normal(0, noise, dst.shape)
        # findHomography converts its input to float32; store float32-representable values so
        # both sides see the same points.
        src = src.astype(np.float32).astype(np.float64)
        dst = dst.astype(np.float32).astype(np.float64)
        found, _ = cv2.findHomography(src, dst, 0)
        kern = opencv_kernel(src, dst)
        if n == 4:
            assert rel_diff(kern, found) < 1e-12, rel_diff(kern, found)
        cases.append({"kind": "random", "src": src.tolist(), "dst": dst.tolist(), "noise_px": noise,
                      "findHomography": found.tolist(), "dlt_opencv_kernel": kern.tolist(),
                      "dlt_hartley": hartley_dlt(src, dst).tolist()})
    # A separate generator, so that the cases above (and the other files) keep their values.
    erng = np.random.default_rng(SEED + 1)
    for n in (8, 20, 40):
        h, src, dst = exact_case(erng, n)
        found, _ = cv2.findHomography(src, dst, 0)
        kern = opencv_kernel(src, dst)
        # The mirror of OpenCV's kernel is checked where the LM cannot move the solution.
        assert rel_diff(kern, found) < 1e-12, rel_diff(kern, found)
        assert rel_diff(found, h) < 1e-12, rel_diff(found, h)
        cases.append({"kind": "exact", "src": src.tolist(), "dst": dst.tolist(), "noise_px": 0.0,
                      "true_h": h.tolist(), "findHomography": found.tolist(),
                      "dlt_opencv_kernel": kern.tolist(), "dlt_hartley": hartley_dlt(src, dst).tolist()})
    for c in cases:
        k, f = np.array(c["dlt_opencv_kernel"]), np.array(c["findHomography"])
        print(f"  homography {c['kind']:6} n={len(c['src']):2d} noise {c['noise_px']}: "
              f"|kernel - findHomography| {rel_diff(k, f):.1e}, "
              f"|hartley - kernel| {rel_diff(np.array(c['dlt_hartley']), k):.1e}")
    dump("homography.json", {"cases": cases,
                             "note": "dlt_opencv_kernel and dlt_hartley are numpy, not OpenCV "
                                     "outputs (see tools/opencv_ref/pose.py)"})


def projection():
    cases = []
    for i in range(8):
        k, d = random_camera(distorted=i > 0)
        rvec = rng.uniform(-2.5, 2.5, 3)
        tvec = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(8, 20)])
        obj = rng.uniform(-4, 4, (10, 3))
        img, jac = cv2.projectPoints(obj, rvec, tvec, k, d)
        cases.append({**cam_json(k, d), "rvec": rvec.tolist(), "tvec": tvec.tolist(), "object_points": obj.tolist(),
                      "image_points": img.reshape(-1, 2).tolist(),
                      # 2N x 15: rvec(3), tvec(3), fx, fy, cx, cy, k1, k2, p1, p2, k3.
                      "jacobian": jac.tolist()})
    rod = []
    for r in [np.zeros(3), np.array([1e-9, -2e-9, 5e-10]), np.array([1e-4, 2e-4, -3e-4]),
              *[rng.uniform(-2, 2, 3) for _ in range(6)],
              np.array([np.pi - 1e-7, 0, 0]), np.array([0, 1, 1]) / np.sqrt(2) * (np.pi - 1e-4)]:
        m, j = cv2.Rodrigues(r)
        back, _ = cv2.Rodrigues(m)
        rod.append({"rvec": r.tolist(), "matrix": m.tolist(), "jacobian_3x9": j.tolist(), "matrix_to_rvec": back.ravel().tolist()})
    dump("projection.json", {"cases": cases, "rodrigues": rod})


def undistortion():
    cases = []
    for _ in range(5):
        k, d = random_camera()
        px = np.column_stack([rng.uniform(0, 2 * k[0, 2], 25), rng.uniform(0, 2 * k[1, 2], 25)])
        default = cv2.undistortPoints(px.reshape(-1, 1, 2), k, d).reshape(-1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-11)
        tight = cv2.undistortPointsIter(px.reshape(-1, 1, 2), k, d, None, None, crit).reshape(-1, 2)
        crit5 = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 5, 0.01)
        five_eps = cv2.undistortPointsIter(px.reshape(-1, 1, 2), k, d, None, None, crit5).reshape(-1, 2)
        cases.append({**cam_json(k, d), "pixels": px.tolist(), "undistortPoints_default": default.tolist(),
                      "undistortPointsIter_tight": tight.tolist(), "tight_criteria": [1000, 1e-11],
                      "undistortPointsIter_5_0p01": five_eps.tolist()})
    dump("undistortion.json", {"cases": cases})


LM_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)


def pnp_case(obj, k, d, rvec, tvec, noise, flags):
    img = cv2.projectPoints(obj, rvec, tvec, k, d)[0].reshape(-1, 2)
    img = img + rng.normal(0, noise, img.shape)
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, k, d, flags=flags)
    sols = [{"rvec": rvecs[i].ravel().tolist(), "tvec": tvecs[i].ravel().tolist(),
             "reprojection_error": float(np.asarray(errs).ravel()[i])} for i in range(n)]
    # What solvePnPGeneric hands to IPPE / IPPE_SQUARE: cv::undistortPoints (5 iterations).
    normalized = cv2.undistortPoints(img.reshape(-1, 1, 2), k, d).reshape(-1, 2)
    r0, t0 = rvecs[0].copy(), tvecs[0].copy()
    rr, tr = cv2.solvePnPRefineLM(obj, img, k, d, r0, t0, LM_CRIT)
    return {**cam_json(k, d), "true_rvec": rvec.tolist(), "true_tvec": tvec.tolist(), "noise_px": noise,
            "object_points": obj.tolist(), "image_points": img.tolist(), "solutions": sols,
            "normalized_points_undistortPoints": normalized.tolist(),
            "refined_best": {"rvec": rr.ravel().tolist(), "tvec": tr.ravel().tolist()}}


def pnp():
    square, board, general = [], [], []
    s = 1.0
    sq_obj = np.array([[-s / 2, s / 2, 0], [s / 2, s / 2, 0], [s / 2, -s / 2, 0], [-s / 2, -s / 2, 0]])
    for i in range(12):
        k, d = random_camera(distorted=i % 2 == 1)
        z = k[0, 0] / 60.0  # about 60 px markers
        rvec = facing_rvec(rng.uniform(0, 60))
        tvec = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), z])
        noise = 0.0 if i < 6 else 0.05
        square.append(pnp_case(sq_obj, k, d, rvec, tvec, noise, cv2.SOLVEPNP_IPPE_SQUARE))
    grid = np.array([[c * 1.0, r * 1.0, 0.0] for r in range(6) for c in range(8)])
    for i in range(4):
        k, d = random_camera()
        rvec = facing_rvec(rng.uniform(0, 50))
        tvec = np.array([rng.uniform(-3, 3) - 3.5, rng.uniform(-3, 3) - 2.5, k[0, 0] / 30.0])
        board.append(pnp_case(grid, k, d, rvec, tvec, 0.1, cv2.SOLVEPNP_ITERATIVE))
    for i in range(4):
        k, d = random_camera()
        # Coplanar points in a plane that is not z = 0.
        plane_r = cv2.Rodrigues(rng.uniform(-0.5, 0.5, 3))[0]
        obj = (plane_r @ np.column_stack([rng.uniform(-3, 3, (12, 2)), np.zeros(12)]).T).T + rng.uniform(-1, 1, 3)
        rvec = facing_rvec(rng.uniform(0, 50))
        tvec = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), k[0, 0] / 40.0])
        general.append(pnp_case(obj, k, d, rvec, tvec, 0.0 if i < 2 else 0.1, cv2.SOLVEPNP_IPPE))
    dump("pnp.json", {"ippe_square": square, "iterative_board": board, "ippe_general": general,
                      "refine_criteria": [LM_CRIT[1], LM_CRIT[2]]})


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    homographies()
    projection()
    undistortion()
    pnp()
