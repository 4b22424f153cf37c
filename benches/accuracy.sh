#!/usr/bin/env bash
# Accuracy of Triple Plane, NeuMIP-like and PCA-15 on every built-in material, on the same
# held-out (view, light) pairs, with model sizes and CPU speed. Writes target/bench-accuracy/
# (models, eval JSON) and prints a Markdown table for docs/BENCHMARKS.md.
#
#   bash benches/accuracy.sh [SIZE] [STEPS]     (defaults 48 and 2000)
set -euo pipefail
cd "$(dirname "$0")/.."
size=${1:-48}
steps=${2:-2000}
out=target/bench-accuracy
mkdir -p "$out"
cargo build --release -q -p btf-viewer
btf=target/release/btf
echo "| material | repr | held-out PSNR (dB) | L1 | DSSIM | FLIP | model KiB | CPU ns/query | train s |"
echo "|---|---|---|---|---|---|---|---|---|"
for m in leather carpet fabric wood stone wallpaper bricks; do
  data="$out/$m.safetensors"
  [ -f "$data" ] || $btf generate --material "$m" --size "$size" --dirs ubo81 -o "$data" 2>/dev/null
  for repr in triple-plane neumip pca; do
    model="$out/$m-$repr.safetensors"
    t0=$(date +%s.%N)
    $btf train "$data" -o "$model" --repr "$repr" --steps "$steps" --checkpoint-every 0 >/dev/null 2>&1
    t1=$(date +%s.%N)
    $btf eval "$model" "$data" --json > "$out/$m-$repr.json"
    python3 - "$out/$m-$repr.json" "$m" "$repr" "$t0" "$t1" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"| {sys.argv[2]} | {sys.argv[3]} | {r['psnr_db']:.2f} | {r['l1']:.4f} | {r['dssim']:.4f} | {r['flip']:.4f} | "
      f"{r['model_bytes']/1024:.0f} | {r['cpu_ns_per_query']:.0f} | {float(sys.argv[5]) - float(sys.argv[4]):.0f} |")
PY
  done
done
