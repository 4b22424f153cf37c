#!/usr/bin/env bash
# Accuracy of Triple Plane, NeuMIP-like and PCA-15 on every built-in material, on the same
# held-out (view, light) pairs, with model sizes and CPU speed. Writes target/bench-accuracy/
# (models, eval JSON) and prints a Markdown table for docs/BENCHMARKS.md.
#
#   bash benches/accuracy.sh [SIZE] [STEPS]     (defaults 48 and 2000)
#
# Environment (all optional): MATERIALS (default: every built-in material), DIRS (the dome of
# views and lights: ubo81, the default, or ubo151, UBO2014's), REPRS (default:
# "triple-plane neumip pca"), TRAIN_ARGS (extra `btf train` flags, e.g. "--hidden 128,128,128
# --u-channels 16"), TAG (suffix of the model file names, so a variant keeps its own files) and
# BTF (a `btf` binary to use instead of building target/release/btf, so that a long run is not
# changed by a rebuild under it).
set -euo pipefail
cd "$(dirname "$0")/.."
size=${1:-48}
steps=${2:-2000}
dirs=${DIRS:-ubo81}
out=target/bench-accuracy
[ "$dirs" = ubo81 ] || out="$out/$dirs"
mkdir -p "$out"
if [ -n "${BTF:-}" ]; then
  btf=$BTF
else
  cargo build --release -q -p btf-viewer
  btf=target/release/btf
fi
echo "| material | repr | held-out PSNR (dB) | L1 | DSSIM | FLIP | model KiB | CPU ns/query | train s |"
echo "|---|---|---|---|---|---|---|---|---|"
materials=${MATERIALS:-leather carpet fabric wood stone wallpaper bricks}
reprs=${REPRS:-triple-plane neumip pca}
train_args=${TRAIN_ARGS:-}
tag=${TAG:+-$TAG}
for m in $materials; do
  data="$out/$m.safetensors"
  [ -f "$data" ] || $btf generate --material "$m" --size "$size" --dirs "$dirs" -o "$data" 2>/dev/null
  for repr in $reprs; do
    model="$out/$m-$repr$tag.safetensors"
    t0=$(date +%s.%N)
    $btf train "$data" -o "$model" --repr "$repr" --steps "$steps" --checkpoint-every 0 $train_args >/dev/null 2>&1
    t1=$(date +%s.%N)
    $btf eval "$model" "$data" --json > "$out/$m-$repr$tag.json"
    python3 - "$out/$m-$repr$tag.json" "$m" "$repr" "$t0" "$t1" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"| {sys.argv[2]} | {sys.argv[3]} | {r['psnr_db']:.2f} | {r['l1']:.4f} | {r['dssim']:.4f} | {r['flip']:.4f} | "
      f"{r['model_bytes']/1024:.0f} | {r['cpu_ns_per_query']:.0f} | {float(sys.argv[5]) - float(sys.argv[4]):.0f} |")
PY
  done
done
