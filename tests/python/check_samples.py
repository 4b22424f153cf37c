"""Independent check of a btf-synth samples file with the `safetensors` Python package.

Usage: check_samples.py FILE EXPECTED.json
EXPECTED.json holds {"shape": [...], "dtype": "F16"|"F32", "views": [[theta, phi], ...],
"spots": [[v, l, y, x, r, g, b], ...], "tolerance": t}. Exits non-zero with a message on any
mismatch; prints "ok" and the number of values checked.
"""
import json
import sys

import numpy as np
from safetensors import safe_open


def main() -> int:
    path, expected_path = sys.argv[1], sys.argv[2]
    with open(expected_path) as f:
        exp = json.load(f)
    with safe_open(path, framework="numpy") as f:
        meta = f.metadata()
        samples = f.get_tensor("samples")
        views = f.get_tensor("view_angles")
    if meta.get("format") != "btf-synth.samples" or meta.get("format_version") != "1":
        print(f"bad metadata: {meta}")
        return 1
    json.loads(meta["meta"])  # the descriptive metadata is JSON
    if list(samples.shape) != exp["shape"]:
        print(f"shape {samples.shape} != {exp['shape']}")
        return 1
    want_dtype = np.float16 if exp["dtype"] == "F16" else np.float32
    if samples.dtype != want_dtype:
        print(f"dtype {samples.dtype} != {want_dtype}")
        return 1
    if not np.allclose(views, np.array(exp["views"], dtype=np.float32), atol=1e-7):
        print("view angles differ")
        return 1
    tol = exp["tolerance"]
    for v, l, y, x, r, g, b in exp["spots"]:
        got = samples[v, l, y, x].astype(np.float64)
        if np.max(np.abs(got - np.array([r, g, b]))) > tol:
            print(f"sample ({v},{l},{y},{x}) = {got}, expected {[r, g, b]}")
            return 1
    print(f"ok {len(exp['spots'])} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
