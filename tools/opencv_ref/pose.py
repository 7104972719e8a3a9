#!/usr/bin/env python3
"""OpenCV reference data for microfid-camera and microfid-pose.

Run by hand (never by CI) with the project venv:

    /work/cvenv/bin/python tools/opencv_ref/pose.py

Writes testdata/opencv/pose/*.json. Every input (cameras, poses, points, noise) is generated
here with a fixed seed and saved next to OpenCV's outputs, so the Rust tests need neither
Python nor OpenCV. Matrices are stored row-major as nested lists.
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
        cases.append({"src": src.tolist(), "dst": dst.tolist(), "noise_px": noise, "findHomography": found.tolist()})
    dump("homography.json", {"cases": cases})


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
    r0, t0 = rvecs[0].copy(), tvecs[0].copy()
    rr, tr = cv2.solvePnPRefineLM(obj, img, k, d, r0, t0, LM_CRIT)
    return {**cam_json(k, d), "true_rvec": rvec.tolist(), "true_tvec": tvec.tolist(), "noise_px": noise,
            "object_points": obj.tolist(), "image_points": img.tolist(), "solutions": sols,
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
