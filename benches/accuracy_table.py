"""The Markdown table of benches/accuracy.sh: one row per material and representation, test and
off-dome PSNR as mean [min-max] over the split seeds, the other figures as means.

    python3 benches/accuracy_table.py DIR TAG "MATERIALS" "REPRS" "SEEDS"
"""

import json
import os
import statistics
import sys

LABELS = {
    "triple-plane": "Triple Plane",
    "neumip": "NeuMIP-like",
    "pca": "PCA-15",
    "pca-all": "PCA-15 fitted on all pairs (UPPER BOUND)",
    "sh": "SH, 3 bands",
}


def spread(values, digits=2):
    if not values:
        return "-"
    m = statistics.fmean(values)
    if len(values) == 1:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{min(values):.{digits}f}-{max(values):.{digits}f}]"


def mean(values, digits):
    values = [v for v in values if v is not None]
    return f"{statistics.fmean(values):.{digits}f}" if values else "-"


def main():
    root, tag, materials, reprs, seeds = sys.argv[1], sys.argv[2], *[a.split() for a in sys.argv[3:6]]
    print(
        "| material | representation | test PSNR dB, mean [min-max] | off-dome PSNR dB | DSSIM | FLIP "
        "| worst pair's share | dead channels | parameters | file KiB | CPU ns/query | fit s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    summary = {}
    for m in materials:
        for r in reprs:
            runs = []
            for s in seeds:
                p = os.path.join(root, f"{m}-{r}-s{s}{tag}.json")
                if os.path.exists(p):
                    runs.append(json.load(open(p)))
            if not runs:
                continue
            rec = [x["recorded"] for x in runs]
            off = [x["off_dome"] for x in runs if "off_dome" in x]
            psnr = [a["psnr_db"] for a in rec]
            summary.setdefault(r, []).append(statistics.fmean(psnr))
            worst = max(a["worst_pairs"][0]["se_share"] for a in rec if a["worst_pairs"])
            # Samples with a colour channel at exactly 0 where the reference is not (evals of
            # older builds do not have it).
            dead = [100 * a["dead_channel_fraction"] for a in rec if "dead_channel_fraction" in a]
            dead = f"{statistics.fmean(dead):.3f} %" if dead else "-"
            print(
                f"| {m} | {LABELS.get(r, r)} | {spread(psnr)} | {spread([a['psnr_db'] for a in off])} "
                f"| {mean([a['dssim'] for a in rec], 4)} | {mean([a['flip'] for a in rec], 4)} "
                f"| {100 * worst:.0f} % | {dead} | {rec[0]['parameters']:,} | {rec[0]['file_bytes'] / 1024:,.0f} "
                f"| {mean([a['cpu_ns_per_query'] for a in rec], 0)} | {mean([x['fit_s'] for x in runs], 1)} |"
            )
    print()
    print("| representation | test PSNR dB, mean over materials |")
    print("|---|---|")
    for r, v in summary.items():
        print(f"| {LABELS.get(r, r)} | {statistics.fmean(v):.2f} |")


if __name__ == "__main__":
    main()
