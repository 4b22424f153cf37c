#!/usr/bin/env bash
# The paper's scale: 400^2 texels on UBO2014's 151 x 151 dome, trained on the fly from the
# generator (samples drawn as they are needed; the whole BTF, 400^2 x 151^2 x 3 values, would be
# 44 GB in f16 and is never materialised). For each material, neural representation and time
# budget: one training run of that budget (its blur and learning-rate schedules follow the
# budget, so each run is annealed when its clock ends it), judged by `btf eval` on the test
# pairs and off the dome, with its steps, throughput and the peak resident memory of the
# training process. PCA-15 and SH do not fit at this size (their fits hold a texels x pairs
# matrix or texels x views x 27 coefficients in memory); the script says so from the library's
# own error.
#
#   bash benches/scale400.sh [BUDGET...]   (default 1m 2m 5m 10m 30m: 48 minutes per material
#                                           and representation, 4.8 hours for the defaults)
#
# Environment: MATERIALS (default "leather carpet bricks"), REPRS (default "triple-plane
# neumip"), SIZE (default 400), BTF (a `btf` binary), EVAL_ONLY=1 (judge the models a previous
# run left in target/bench-scale400/ again, no training), DFMF=FILE.btf (train from that DFMF
# file instead of the generator, the real-data path: e.g. `btf convert
# procedural:bricks:400:ubo151:1 bricks.btf`, a generated material standing in for a measured
# one; MATERIALS then names its one row, the test pairs are the file's, and there is no
# off-dome set and no PCA / SH row).
# Writes target/bench-scale400/ and prints a Markdown table.
set -euo pipefail
cd "$(dirname "$0")/.."
budgets=${*:-1m 2m 5m 10m 30m}
size=${SIZE:-400}
materials=${MATERIALS:-leather carpet bricks}
reprs=${REPRS:-triple-plane neumip}
out=target/bench-scale400
mkdir -p "$out"
if [ -n "${BTF:-}" ]; then
  btf=$BTF
else
  cargo build --release -q -p btf-viewer
  btf=target/release/btf
fi
echo "| material | representation | budget | test PSNR dB | off-dome PSNR dB | steps | M samples/s | peak RSS MB |"
echo "|---|---|---|---|---|---|---|---|"
# From a DFMF file: its model files tagged, and no off-dome set (the generator is not there).
tag=${DFMF:+-dfmf}
off_dome=$([ -n "${DFMF:-}" ] || echo "--off-dome 100")
for m in $materials; do
  data=${DFMF:-procedural:$m:$size:ubo151:1}
  for repr in $reprs; do
    for budget in $budgets; do
      model="$out/$m$tag-$repr-$budget.safetensors"
      if [ "${EVAL_ONLY:-0}" != 1 ]; then
        /usr/bin/time -f "%M" -o "$model.rss" \
          $btf train "$data" -o "$model" --repr "$repr" --time "$budget" --steps 1000000 \
          --checkpoint-every 0 >/dev/null 2>"$model.train.log"
      fi
      $btf eval "$model" "$data" --json $off_dome --slices 2 --max-samples 262144 > "$model.json"
      python3 -c '
import json, struct, sys
f, m, repr_, budget, rss_kb = sys.argv[1:6]
r = json.load(open(f + ".json"))
# The training record: steps and throughput of the model as it was written.
with open(f, "rb") as h:
    n = struct.unpack("<Q", h.read(8))[0]
    meta = json.loads(h.read(n))["__metadata__"]
st = json.loads(meta["training"]).get("status") or {}
rec, off = (r["recorded"], r["off_dome"]) if "off_dome" in r else (r, None)
row = [m, repr_, budget, "%.2f" % rec["psnr_db"], "%.2f" % off["psnr_db"] if off else "-",
       str(st.get("step", "-")), "%.2f" % (st.get("samples_per_s", 0) / 1e6), str(int(rss_kb) // 1024)]
print("| " + " | ".join(row) + " |")
' "$model" "$m" "$repr" "$budget" "$(cat "$model.rss")"
    done
  done
  [ -n "${DFMF:-}" ] && continue
  for repr in pca sh; do
    if ! $btf train "$data" -o "$out/$m-$repr.safetensors" --repr "$repr" >/dev/null 2>"$out/$m-$repr.train.log"; then
      echo "| $m | $repr | - | does not fit: $(tail -1 "$out/$m-$repr.train.log" | sed 's/|/ /g') | | | | |"
    fi
  done
done
