"""Rebuilds a btf-synth model from its file with the snippet in docs/FORMATS.md and compares
its outputs with ours.

Usage: check_model.py FORMATS.md MODEL EXPECTED.json
EXPECTED.json: {"queries": [[u, v, vx, vy, vz, lx, ly, lz, r, g, b], ...], "tolerance": t}
The snippet is taken from the documentation itself, so the documentation is what is tested.
"""
import json
import sys

import numpy as np


def main() -> int:
    doc_path, model_path, expected_path = sys.argv[1:4]
    doc = open(doc_path).read()
    snippet = doc.split("Evaluating one query in Python")[1].split("```python\n")[1].split("```")[0]
    snippet = snippet.replace('"model.safetensors"', repr(model_path))
    env: dict = {}
    exec(compile(snippet, "docs/FORMATS.md", "exec"), env)
    exp = json.load(open(expected_path))
    worst = 0.0
    for q in exp["queries"]:
        u, v, *rest = q
        view, light, want = rest[0:3], rest[3:6], np.array(rest[6:9])
        got = env["query"](u, v, view, light)
        worst = max(worst, float(np.max(np.abs(got - want))))
    if worst > exp["tolerance"]:
        print(f"max difference {worst} > {exp['tolerance']}")
        return 1
    print(f"ok {len(exp['queries'])} queries, max difference {worst:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
