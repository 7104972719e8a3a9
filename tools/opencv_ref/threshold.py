#!/usr/bin/env python3
"""OpenCV reference outputs for microfid-threshold (run by hand, never by CI).

Run through the documented driver, from the repository root (see docs/opencv-parity.md):

    .venv-opencv/bin/python tools/opencv_reference.py threshold

Writes
  testdata/threshold/            small synthetic inputs generated here (deterministic seed)
  testdata/opencv/threshold/     OpenCV outputs (PNG) and manifest.json

The Rust parity tests (crates/microfid-threshold/tests/opencv_parity.rs) read manifest.json
and compare every entry. Adaptive-threshold inputs:

* testdata/threshold/pattern_160x120.png, a numpy-drawn pattern (full case matrix);
* testdata/golden/many-markers.png, a frame rendered by microfid-synth (committed by the golden
  suite, only read here): a selection of cases plus the detector's own setting;
* the real photos left01.jpg and left12.jpg from ../shared/datasets/opencv-left/ relative to
  the repository root: the full case matrix on a 320 x 240 crop, and a selection of cases plus
  the detector's setting on the full 640 x 480 frame. They are decoded by OpenCV here and by
  the `image` crate in the tests; the decoders differ (libjpeg-turbo vs zune-jpeg), so OpenCV's
  decoding of the full frame is committed as testdata/threshold/<photo>_opencv_decoded.png and
  is the exact parity input (the manifest stores its FNV-1a 64 checksum).

The full case matrix is not run on the 640 x 480 frames because the outputs of the noisy frames
barely compress (about 24 kB per case), so 80 cases would commit about 2 MB per frame.

Binary outputs are stored bit-packed: one 8-bit PNG holds up to 8 binary results, bit `i`
of a pixel is 1 where result `i` (listed in the manifest entry "cases") is non-zero. All
binary outputs use max_value = 255, so the result is exactly `255 * bit`.
"""

import json
import os

import cv2
import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
IN_DIR = os.path.join(ROOT, "testdata", "threshold")
OUT_DIR = os.path.join(ROOT, "testdata", "opencv", "threshold")
SHARED = os.path.join(ROOT, "..", "shared", "datasets", "opencv-left")

BLOCKS = [3, 5, 11, 31, 51]
CS = [-3.0, 0.0, 2.5, 7.0]
METHODS = {"mean": cv2.ADAPTIVE_THRESH_MEAN_C, "gaussian": cv2.ADAPTIVE_THRESH_GAUSSIAN_C}
TYPES = {"binary": cv2.THRESH_BINARY, "binary_inv": cv2.THRESH_BINARY_INV}


def fnv1a64(data: bytes) -> str:
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def fnv1a64_np(arr: np.ndarray) -> str:
    # Vectorising FNV is awkward; images are small (<= 640x480), a Python loop is fine.
    return fnv1a64(np.ascontiguousarray(arr).tobytes())


def rel(path: str) -> str:
    return os.path.relpath(path, ROOT).replace(os.sep, "/")


def make_pattern(w=160, h=120, seed=12345) -> np.ndarray:
    """Gradients, dark/bright squares, a disc and Gaussian noise: a varied 8-bit test frame."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    img = 40.0 + 150.0 * x / (w - 1) + 30.0 * np.sin(y / 9.0)
    # Squares (marker-like) of both polarities.
    for i, (cx, cy, s, v) in enumerate(
        [(30, 30, 18, 15.0), (80, 40, 24, 230.0), (125, 35, 14, 60.0), (40, 90, 20, 200.0),
         (100, 90, 30, 10.0), (145, 100, 10, 250.0)]
    ):
        img[cy - s // 2: cy + s // 2, cx - s // 2: cx + s // 2] = v
        if i % 2 == 0:  # inner square for a nested contrast structure
            q = s // 4
            img[cy - q: cy + q, cx - q: cx + q] = 255.0 - v
    disc = (x - 70) ** 2 + (y - 70) ** 2 < 12 ** 2
    img[disc] = 128.0
    img += rng.normal(0.0, 6.0, size=img.shape)
    # A few salt-and-pepper pixels and an exactly flat strip (ties between src and mean).
    salt = rng.integers(0, w * h, size=40)
    img.flat[salt[:20]] = 255.0
    img.flat[salt[20:]] = 0.0
    img[h - 6:, :] = 100.0
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def make_color(w=64, h=48, seed=777) -> np.ndarray:
    """RGB (not BGR) colour test image: random colours plus saturated ramps."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    ramp = np.linspace(0, 255, w).astype(np.uint8)
    rgb[0, :, 0] = ramp
    rgb[1, :, 1] = ramp
    rgb[2, :, 2] = ramp
    rgb[3, :, :] = ramp[:, None]
    rgb[4, :8, :] = 255
    rgb[5, :8, :] = 0
    return rgb


def write_png(path: str, img: np.ndarray) -> None:
    ok = cv2.imwrite(path, img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise RuntimeError(f"cannot write {path}")


def full_matrix() -> list:
    """Every METHODS x BLOCKS x CS x TYPES case."""
    return [{"method": m, "block_size": b, "c": c, "type": t}
            for m in METHODS for b in BLOCKS for c in CS for t in TYPES]


# A selection for the 640 x 480 (and larger) frames: both methods and types, several block
# sizes and offsets.
SELECTED = [{"method": m, "block_size": b, "c": c, "type": t}
            for m in METHODS for (b, c) in [(5, -3.0), (11, 2.5), (31, 0.0), (51, 7.0)]
            for t in TYPES]

# The marker detector's threshold (crates/microfid-detect/src/config.rs: one MEAN local mean,
# block 31, threshold_offset 7). The bright mask `src - mean > 7` is THRESH_BINARY with C = -7;
# the dark mask `mean - src > 7` is THRESH_BINARY_INV with C = 8 (OpenCV's BINARY_INV with
# C = 7 selects `mean - src >= 7`, one grey level more). All three are recorded.
DETECTOR = [{"method": "mean", "block_size": 31, "c": -7.0, "type": "binary", "detector": "bright"},
            {"method": "mean", "block_size": 31, "c": 7.0, "type": "binary_inv"},
            {"method": "mean", "block_size": 31, "c": 8.0, "type": "binary_inv", "detector": "dark"},
            {"method": "gaussian", "block_size": 31, "c": -7.0, "type": "binary"},
            {"method": "gaussian", "block_size": 31, "c": 7.0, "type": "binary_inv"}]


def packed_threshold_entries(name: str, src: np.ndarray, input_desc: dict, cases: list) -> list:
    """The given adaptive-threshold cases, 8 per packed PNG."""
    cases = [dict(c) for c in cases]
    entries = []
    for k in range(0, len(cases), 8):
        chunk = cases[k: k + 8]
        packed = np.zeros(src.shape, dtype=np.uint8)
        for bit, case in enumerate(chunk):
            out = cv2.adaptiveThreshold(
                src, 255, METHODS[case["method"]], TYPES[case["type"]], case["block_size"], case["c"]
            )
            vals = set(np.unique(out).tolist())
            assert vals <= {0, 255}, vals
            case["count_nonzero"] = int(np.count_nonzero(out))
            packed |= ((out != 0).astype(np.uint8) << bit)
        fname = f"{name}_adaptive_{k // 8:02d}.png"
        write_png(os.path.join(OUT_DIR, fname), packed)
        entries.append({"input": input_desc, "output": rel(os.path.join(OUT_DIR, fname)),
                        "max_value": 255, "cases": chunk})
    return entries


def main() -> None:
    os.makedirs(IN_DIR, exist_ok=True)
    os.makedirs(OUT_DIR, exist_ok=True)

    # ---------------------------------------------------------------- inputs
    pattern = make_pattern()
    pattern_path = os.path.join(IN_DIR, "pattern_160x120.png")
    write_png(pattern_path, pattern)
    color_rgb = make_color()
    color_path = os.path.join(IN_DIR, "color_rgb_64x48.png")
    write_png(color_path, cv2.cvtColor(color_rgb, cv2.COLOR_RGB2BGR))
    rng = np.random.default_rng(4242)
    rgba = np.concatenate(
        [make_color(40, 30, seed=99), rng.integers(0, 256, size=(30, 40, 1), dtype=np.uint8)], axis=2
    )
    rgba_path = os.path.join(IN_DIR, "color_rgba_40x30.png")
    write_png(rgba_path, cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
    # Re-read to make sure the committed PNG is exactly what we compute on.
    assert np.array_equal(cv2.imread(pattern_path, cv2.IMREAD_UNCHANGED), pattern)

    manifest = {
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
        "generator": "tools/opencv_ref/threshold.py",
        "packing": "bit i of each output pixel = (OpenCV result for cases[i]) != 0; max_value 255",
        "adaptive": [],
        "gray": [],
        "box_filter": [],
        "gaussian_blur": [],
        "gaussian_kernels": [],
    }

    # ---------------------------------------------------------------- adaptive threshold
    pattern_desc = {"path": rel(pattern_path), "kind": "png", "fnv1a64": fnv1a64_np(pattern)}
    manifest["adaptive"] += packed_threshold_entries("pattern", pattern, pattern_desc,
                                                     full_matrix())
    # A frame rendered by microfid-synth (the golden suite's 12-marker scene, read only).
    golden_path = os.path.join(ROOT, "testdata", "golden", "many-markers.png")
    golden = cv2.imread(golden_path, cv2.IMREAD_UNCHANGED)
    if golden is None or golden.ndim != 2 or golden.dtype != np.uint8:
        raise FileNotFoundError(f"{golden_path}: expected an 8-bit grey PNG")
    golden_desc = {"path": rel(golden_path), "kind": "png", "fnv1a64": fnv1a64_np(golden),
                   "rendered_by": "microfid-synth (testdata/golden, UPDATE_GOLDEN=1)"}
    manifest["adaptive"] += packed_threshold_entries("many_markers", golden, golden_desc,
                                                     SELECTED + DETECTOR)
    for photo in ["left01.jpg", "left12.jpg"]:
        stem = photo.split(".")[0]
        ppath = os.path.join(SHARED, photo)
        img = cv2.imread(ppath, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(ppath)
        # JPEG decoders differ in the last bits (libjpeg-turbo here, zune-jpeg in the `image`
        # crate), so OpenCV's decoding of the full frame is committed as the exact input; the
        # Rust test also decodes the JPEG from ../shared and checks it is close to it.
        dec_path = os.path.join(IN_DIR, stem + "_opencv_decoded.png")
        write_png(dec_path, img)
        desc = {"path": "../shared/datasets/opencv-left/" + photo, "kind": "jpeg_gray",
                "fnv1a64": fnv1a64_np(img), "width": img.shape[1], "height": img.shape[0],
                "decoded": rel(dec_path), "decoded_fnv1a64": fnv1a64_np(img)}
        manifest["adaptive"] += packed_threshold_entries(stem + "_full", img, desc,
                                                         SELECTED + DETECTOR)
        # The full case matrix on a 320 x 240 crop (keeps the committed outputs small).
        cx, cy, cw, ch = 160, 120, 320, 240
        crop = np.ascontiguousarray(img[cy: cy + ch, cx: cx + cw])
        crop_desc = dict(desc, crop=[cx, cy, cw, ch])
        manifest["adaptive"] += packed_threshold_entries(stem, crop, crop_desc, full_matrix())

    # ---------------------------------------------------------------- grayscale
    for path, code, arr in [(color_path, cv2.COLOR_RGB2GRAY, color_rgb),
                            (rgba_path, cv2.COLOR_RGBA2GRAY, rgba)]:
        gray = cv2.cvtColor(arr, code)
        out = os.path.join(OUT_DIR, "gray_" + os.path.basename(path))
        write_png(out, gray)
        manifest["gray"].append({"input": rel(path), "output": rel(out),
                                 "code": "RGB2GRAY" if code == cv2.COLOR_RGB2GRAY else "RGBA2GRAY"})

    # ---------------------------------------------------------------- box filter (8U, normalised)
    for k in [3, 5, 15, 17, 31]:
        out_img = cv2.boxFilter(pattern, -1, (k, k), normalize=True,
                                borderType=cv2.BORDER_REPLICATE | cv2.BORDER_ISOLATED)
        out = os.path.join(OUT_DIR, f"box_pattern_k{k}.png")
        write_png(out, out_img)
        manifest["box_filter"].append({"input": rel(pattern_path), "output": rel(out), "ksize": k})
    out_img = cv2.boxFilter(pattern, -1, (7, 3), normalize=True,
                            borderType=cv2.BORDER_REPLICATE | cv2.BORDER_ISOLATED)
    out = os.path.join(OUT_DIR, "box_pattern_k7x3.png")
    write_png(out, out_img)
    manifest["box_filter"].append({"input": rel(pattern_path), "output": rel(out),
                                   "ksize_x": 7, "ksize_y": 3})

    # ---------------------------------------------------------------- Gaussian blur (8U fixed point)
    for k, sigma in [(3, 0.0), (5, 0.0), (7, 0.0), (9, 0.0), (11, 0.0), (15, 0.0), (31, 0.0),
                     (0, 1.5), (9, 2.0), (5, 0.7)]:
        out_img = cv2.GaussianBlur(pattern, (k, k), sigma,
                                   borderType=cv2.BORDER_REPLICATE | cv2.BORDER_ISOLATED)
        out = os.path.join(OUT_DIR, f"gauss_pattern_k{k}_s{sigma:g}.png")
        write_png(out, out_img)
        manifest["gaussian_blur"].append({"input": rel(pattern_path), "output": rel(out),
                                          "ksize": k, "sigma": sigma})

    # ---------------------------------------------------------------- Gaussian kernels (CV_64F)
    for n, sigma in [(n, 0.0) for n in range(3, 52, 2)] + [(5, 1.0), (9, 2.0), (13, 0.5), (21, 3.3)]:
        kern = cv2.getGaussianKernel(n, sigma, cv2.CV_64F).ravel()
        manifest["gaussian_kernels"].append({"ksize": n, "sigma": sigma,
                                             "values": [float(v) for v in kern]})

    with open(os.path.join(OUT_DIR, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=None, separators=(",", ":"))
        f.write("\n")
    print("wrote", rel(OUT_DIR), "with", len(manifest["adaptive"]), "packed adaptive files")


if __name__ == "__main__":
    main()
