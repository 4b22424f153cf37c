"""Independent check of a UBO2003-style ZIP archive with btf-extractor 1.7.0 (`Ubo2003`).

Usage: check_ubo2003.py ARCHIVE.zip EXPECTED.json

EXPECTED.json (written by tests/tests/dfmf_btf_extractor.rs) holds what our reader returns:
width, height, views and lights as [[theta, phi], ...] in whole degrees, codes (our decoded
8-bit values, flat [view][light][y][x][rgb], y = 0 top) and tolerance (in 8-bit codes).
btf-extractor parses the angles from the file names itself and decodes each JPEG with
simplejpeg (libjpeg-turbo) into BGR; we decode with the `image` crate (zune-jpeg). The two
decoders may differ by a code or two (IDCT and chroma upsampling), hence the tolerance.
Prints "ok N values" and the largest difference; exits 1 with a message on any mismatch.
"""
import json
import sys

import numpy as np
from btf_extractor import Ubo2003


def main() -> int:
    path, expected_path = sys.argv[1], sys.argv[2]
    with open(expected_path) as f:
        exp = json.load(f)
    w, h, views, lights = exp["width"], exp["height"], exp["views"], exp["lights"]
    codes = np.array(exp["codes"], dtype=np.int32).reshape((len(views), len(lights), h, w, 3))
    btf = Ubo2003(path)
    want = {(int(tl), int(pl), int(tv), int(pv)) for tv, pv in views for tl, pl in lights}
    if set(btf.angles_set) != want:
        print(f"angle sets differ: btf-extractor {sorted(btf.angles_set)}, ours {sorted(want)}")
        return 1
    worst, checked = 0, 0
    for vi, (tv, pv) in enumerate(views):
        for li, (tl, pl) in enumerate(lights):
            img = btf.angles_to_image(int(tl), int(pl), int(tv), int(pv))
            if img.shape != (h, w, 3):
                print(f"image ({tl}, {pl}, {tv}, {pv}) has shape {img.shape}")
                return 1
            d = np.abs(img[..., ::-1].astype(np.int32) - codes[vi, li])
            worst = max(worst, int(d.max()))
            if d.max() > exp["tolerance"]:
                y, x, c = np.unravel_index(np.argmax(d), d.shape)
                print(f"view {vi} light {li} texel ({x}, {y}) channel {c} differs by {d[y, x, c]} codes")
                return 1
            checked += d.size
    print(f"ok {checked} values; max |btf-extractor - ours| = {worst} codes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
