#!/usr/bin/env bash
# Test-pair PSNR of the 48^2 protocol's Triple Plane models (REPRS=triple-plane bash
# benches/accuracy.sh 48 writes them to target/bench-accuracy/ubo81-48), as trained (f32) and
# with the reduced precision FLAGS asks `btf eval` for: `--mlp int8`, `--mlp f16`, `--planes f16`
# or several. One line per model: material seed f32_dB reduced_dB difference.
#   bash benches/precision_accuracy.sh --planes f16
#   bash benches/precision_accuracy.sh --planes f16 --mlp int8
# Environment: TAG (the accuracy run's file suffix, none by default), BTF (the binary, default
# target/release/btf), SIZE / DIRS (default 48 / ubo81).
set -euo pipefail
[ $# -gt 0 ] || { echo "usage: $0 EVAL_FLAGS... (e.g. --planes f16, --mlp int8)" >&2; exit 2; }
cd "$(dirname "$0")/.."
d=target/bench-accuracy/${DIRS:-ubo81}-${SIZE:-48}
btf=${BTF:-target/release/btf}
tag=${TAG:+-$TAG}
psnr() { RAYON_NUM_THREADS=2 "$btf" eval "$@" --slices 0 --json 2>/dev/null | python3 -c "import json,sys; print(json.load(sys.stdin)['psnr_db'])"; }
echo "material seed f32 $* difference"
for m in ${MATERIALS:-leather carpet fabric wood stone wallpaper bricks}; do
  for s in ${SEEDS:-1 2 3}; do
    f=$d/$m-triple-plane-s$s$tag.safetensors
    [ -f "$f" ] || { echo "missing $f: run REPRS=triple-plane bash benches/accuracy.sh ${SIZE:-48} first" >&2; exit 1; }
    a=$(psnr "$f" "$d/$m.safetensors")
    b=$(psnr "$f" "$d/$m.safetensors" "$@")
    echo "$m $s $a $b $(python3 -c "print(f'{$b - $a:+.4f}')")"
  done
done
