"""Independent check of a DFMF (UBO2014 .btf) file with the PyPI package btf-extractor 1.7.0.

Usage: check_dfmf.py FILE.btf EXPECTED.json

EXPECTED.json (written by tests/tests/dfmf_btf_extractor.rs) holds what our reader returns:
  width, height, colour_model (0 or 11), cosine_flag (true/false),
  views, lights: [[theta, phi], ...] in radians,
  raw:        our values in the file's quantity, flat [view][light][y][x][rgb] (y = 0 top),
  canonical:  our values x cos(theta_light) where the file excludes the cosine, same layout,
  channels:   our factorised channels before the colour transform, same layout,
  tolerance:  {channel, rgb, angle_deg} (see the Rust test for what bounds each).

What btf-extractor does (its C++ reader, btf.hh): `angles_to_image(tl, pl, tv, pv)` (degrees,
rounded to 0.1 as in its `angles_vs_index_dict`) returns height x width x 3 in BGR order; its
rows are the file's rows flipped (y -> H-1-y), which is our orientation; colour model 11 uses
U = c1 * Y + eps (btflib and we use c1 * (Y + eps)) and clamps RGB to [0, 1]; it ignores the
cosine flag, the colour mean and the transform.

Checks, for every (view, light) image and every texel:
1. btf-extractor's angles equal ours (to its 0.1 degree rounding).
2. Colour model 0: its values equal our raw values (within the channel tolerance).
   Colour model 11: its values equal its own formula applied to our channels and clamped
   (within the rgb tolerance), and differ from our btflib-formula values by no more than the
   two formulas' difference plus that tolerance.
3. Our canonical values are the raw ones times cos(theta_light) of btf-extractor's light angle
   when the file excludes the cosine, and equal to them when it includes it.
4. Negative control: with the rows flipped, the values would not match (the orientation is
   really tested by these fixtures).
Prints "ok N values ..." and the largest differences; exits 1 with a message on any mismatch.
"""
import json
import math
import sys

import numpy as np
from btf_extractor import Ubo2014

EPS = 1e-5
YUV_TO_RGB = np.array([[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]])


def yuv_to_rgb(y, u, v):
    yuv = np.stack([y, u, v], axis=-1)
    return yuv @ YUV_TO_RGB.T


def extractor_formula(c):
    """btf-extractor's colour model 11 (U = c1 * Y + eps), clamped to [0, 1]."""
    y = np.exp(c[..., 0]) - EPS
    return np.clip(yuv_to_rgb(y, c[..., 1] * y + EPS, c[..., 2] * y + EPS), 0.0, 1.0)


def btflib_formula(c):
    """btflib's colour model 11 (U = c1 * (Y + eps)), not clamped."""
    e = np.exp(c[..., 0])
    return yuv_to_rgb(e - EPS, c[..., 1] * e, c[..., 2] * e)


def angle_diff_deg(a, b):
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def main() -> int:
    path, expected_path = sys.argv[1], sys.argv[2]
    with open(expected_path) as f:
        exp = json.load(f)
    w, h = exp["width"], exp["height"]
    views, lights = exp["views"], exp["lights"]
    nv, nl = len(views), len(lights)
    shape = (nv, nl, h, w, 3)
    raw = np.array(exp["raw"], dtype=np.float64).reshape(shape)
    canonical = np.array(exp["canonical"], dtype=np.float64).reshape(shape)
    channels = np.array(exp["channels"], dtype=np.float64).reshape(shape)
    tol = exp["tolerance"]

    btf = Ubo2014(path)
    if tuple(btf.img_shape) != (w, h, 3):
        print(f"img_shape {btf.img_shape}, expected {(w, h, 3)}")
        return 1
    index = btf.angles_vs_index_dict
    if len(index) != nv * nl:
        print(f"{len(index)} angle conditions, expected {nv * nl}")
        return 1

    worst = {"value": 0.0, "formula_gap": 0.0, "angle": 0.0, "cosine": 0.0}
    checked = 0
    flipped_gap = 0.0
    for key, (li, vi) in index.items():
        tl, pl, tv, pv = key
        # 1. Angles.
        for (theta, phi), (kt, kp), what in [
            (lights[li], (tl, pl), "light"),
            (views[vi], (tv, pv), "view"),
        ]:
            dt = abs(math.degrees(theta) - kt)
            dp = angle_diff_deg(math.degrees(phi), kp) if math.degrees(theta) > 0.01 else 0.0
            worst["angle"] = max(worst["angle"], dt, dp)
            if dt > tol["angle_deg"] or dp > tol["angle_deg"]:
                print(f"{what} {li if what == 'light' else vi}: btf-extractor says ({kt}, {kp}) deg, "
                      f"ours ({math.degrees(theta):.4f}, {math.degrees(phi):.4f})")
                return 1
        # 2. Values.
        img = btf.angles_to_image(*key)
        if img.shape != (h, w, 3):
            print(f"image {key} has shape {img.shape}")
            return 1
        theirs = img[..., ::-1].astype(np.float64)  # BGR -> RGB
        ours = raw[vi, li]
        # Negative control: the other row order would not match (so the orientation is tested).
        flipped_gap = max(flipped_gap, float(np.abs(theirs[::-1] - np.clip(ours, 0.0, 1.0)).max()))
        if exp["colour_model"] == 0:
            d = np.abs(theirs - ours)
            worst["value"] = max(worst["value"], float(d.max()))
            if d.max() > tol["channel"]:
                y, x, c = np.unravel_index(np.argmax(d), d.shape)
                print(f"view {vi} light {li} texel ({x}, {y}) channel {c}: btf-extractor {theirs[y, x, c]}, "
                      f"ours {ours[y, x, c]} (tolerance {tol['channel']})")
                return 1
        else:
            c = channels[vi, li]
            want = extractor_formula(c)
            d = np.abs(theirs - want)
            worst["value"] = max(worst["value"], float(d.max()))
            if d.max() > tol["rgb"]:
                y, x, ch = np.unravel_index(np.argmax(d), d.shape)
                print(f"view {vi} light {li} texel ({x}, {y}) channel {ch}: btf-extractor {theirs[y, x, ch]}, "
                      f"its formula on our channels {want[y, x, ch]} (tolerance {tol['rgb']})")
                return 1
            ours_btflib = btflib_formula(c)
            if np.abs(ours_btflib - ours).max() > tol["rgb"]:
                print(f"view {vi} light {li}: our RGB is not the btflib formula of our channels")
                return 1
            gap = np.abs(want - np.clip(ours_btflib, 0.0, 1.0))
            worst["formula_gap"] = max(worst["formula_gap"], float(gap.max()))
            if (np.abs(theirs - np.clip(ours, 0.0, 1.0)) > gap + tol["rgb"]).any():
                print(f"view {vi} light {li}: btf-extractor and ours differ by more than the formulas do")
                return 1
        # 3. Cosine, from btf-extractor's light angle.
        if exp["cosine_flag"]:
            if np.abs(canonical[vi, li] - ours).max() > 0.0:
                print(f"light {li}: the file includes the cosine, yet canonical != raw")
                return 1
        else:
            cos = math.cos(math.radians(tl))
            slack = math.sin(math.radians(tl)) * math.radians(tol["angle_deg"])
            d = np.abs(canonical[vi, li] - ours * cos)
            worst["cosine"] = max(worst["cosine"], float(d.max()))
            if (d > np.abs(ours) * slack + 1e-6).any():
                print(f"light {li} (theta {tl} deg): canonical != raw x cos(theta_light)")
                return 1
        checked += theirs.size
    if h > 1 and flipped_gap <= 10 * max(tol["rgb"], tol["channel"]):
        print(f"rows flipped would match too (gap {flipped_gap}): the fixture cannot test the orientation")
        return 1
    print(f"ok {checked} values; max |btf-extractor - expected| = {worst['value']:.3g}, "
          f"max formula gap = {worst['formula_gap']:.3g}, max angle difference = {worst['angle']:.3g} deg, "
          f"max cosine residual = {worst['cosine']:.3g}, flipped rows would differ by {flipped_gap:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
