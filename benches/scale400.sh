#!/usr/bin/env bash
# The paper's scale: 400^2 texels on UBO2014's 151 x 151 dome, trained on the fly from the
# generator (samples drawn as they are needed; the whole BTF, 400^2 x 151^2 x 3 values, would be
# 44 GB in f16 and is never materialised). For each material and neural representation: one
# training run of TIME with snapshots after 1, 2, 5, 10 (and 30) minutes, each judged by
# `btf eval` on the test pairs (and off the dome), the peak resident memory of the training
# process, and its throughput. PCA-15 and SH do not fit at this size (their fits hold a texels x
# pairs matrix or texels x views x 27 coefficients in memory); the script says so from the
# library's own error.
#
#   bash benches/scale400.sh [TIME]     (default 30m: 3 materials x 2 representations = 3 hours)
#
# Environment: MATERIALS (default "leather carpet bricks"), REPRS (default "triple-plane
# neumip"), SIZE (default 400), SNAPSHOTS (default "1m,2m,5m,10m"), BTF (a `btf` binary).
# Writes target/bench-scale400/ and prints a Markdown table.
set -euo pipefail
cd "$(dirname "$0")/.."
time_budget=${1:-30m}
size=${SIZE:-400}
materials=${MATERIALS:-leather carpet bricks}
reprs=${REPRS:-triple-plane neumip}
snapshots=${SNAPSHOTS:-1m,2m,5m,10m}
out=target/bench-scale400
mkdir -p "$out"
if [ -n "${BTF:-}" ]; then
  btf=$BTF
else
  cargo build --release -q -p btf-viewer
  btf=target/release/btf
fi
echo "| material | representation | after | test PSNR dB | off-dome PSNR dB | steps | M samples/s | peak RSS MB |"
echo "|---|---|---|---|---|---|---|---|"
for m in $materials; do
  data="procedural:$m:$size:ubo151:1"
  for repr in $reprs; do
    model="$out/$m-$repr.safetensors"
    /usr/bin/time -f "%M" -o "$out/$m-$repr.rss" \
      $btf train "$data" -o "$model" --repr "$repr" --time "$time_budget" --steps 1000000 \
      --snapshots "$snapshots" --checkpoint-every 0 >/dev/null 2>"$out/$m-$repr.train.log"
    rss_mb=$(( $(cat "$out/$m-$repr.rss") / 1024 ))
    for f in "$out/$m-$repr".at-*s.safetensors "$model"; do
      $btf eval "$f" "$data" --json --off-dome 100 --slices 2 --max-samples 262144 > "$f.json"
      python3 -c '
import json, sys
f, m, repr_, rss = sys.argv[1:5]
r = json.load(open(f + ".json"))
# The training record: steps, throughput and time of the model as it was written.
import struct
with open(f, "rb") as h:
    n = struct.unpack("<Q", h.read(8))[0]
    meta = json.loads(h.read(n))["__metadata__"]
st = json.loads(meta["training"]).get("status") or {}
after = f"{st.get(\"elapsed_s\", 0) / 60:.1f} min"
print(f"| {m} | {repr_} | {after} | {r[\"recorded\"][\"psnr_db\"]:.2f} | {r[\"off_dome\"][\"psnr_db\"]:.2f} | "
      f"{st.get(\"step\", \"-\")} | {st.get(\"samples_per_s\", 0) / 1e6:.2f} | {rss} |")
' "$f" "$m" "$repr" "$rss_mb"
    done
  done
  for repr in pca sh; do
    if ! $btf train "$data" -o "$out/$m-$repr.safetensors" --repr "$repr" >/dev/null 2>"$out/$m-$repr.train.log"; then
      echo "| $m | $repr | - | does not fit: $(tail -1 "$out/$m-$repr.train.log" | sed 's/|/ /g') | | | | |"
    fi
  done
done
