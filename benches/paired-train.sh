#!/usr/bin/env bash
# Training throughput of two `btf` builds compared where the host's speed moves between runs
# (a shared cloud VM's can move 1.5-2x within minutes, so runs one after the other compare the
# host, not the code): both builds train at once, one thread each, each pinned to its own core,
# and the cores are swapped every other round. Prints each round's samples/s and ratio (B / A),
# then the median ratio. Needs two cores and `taskset` (util-linux).
#
#   bash benches/paired-train.sh BTF_A BTF_B DATA [ROUNDS] [STEPS]
#
# DATA: anything `btf train` reads (a BTF file, `procedural:leather:64:ubo81:1`, ...); ROUNDS
# default 6, STEPS (per run) default 300. Every run writes its model to a temporary folder that
# is removed at the end.
set -euo pipefail
if [ $# -lt 3 ]; then
  sed -n '2,12p' "$0"
  exit 2
fi
a=$1 b=$2 data=$3 rounds=${4:-6} steps=${5:-300}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
run() { # binary core out
  RAYON_NUM_THREADS=1 taskset -c "$2" "$1" train "$data" --steps "$steps" --checkpoint-every 0 \
    -o "$tmp/$2.safetensors" 2>&1 | grep -oE '[0-9.]+ M samples/s' | tail -1 | cut -d' ' -f1 > "$3"
}
ratios=()
for r in $(seq 1 "$rounds"); do
  if [ $((r % 2)) = 1 ]; then ca=0 cb=1; else ca=1 cb=0; fi
  run "$a" "$ca" "$tmp/a" &
  pa=$!
  run "$b" "$cb" "$tmp/b" &
  pb=$!
  wait "$pa" && wait "$pb" || { echo "round $r: a training run failed (try it alone: $a train $data)" >&2; exit 1; }
  sa=$(cat "$tmp/a") sb=$(cat "$tmp/b")
  if [ -z "$sa" ] || [ -z "$sb" ]; then
    echo "round $r: no samples/s in a run's output (A: '$sa', B: '$sb')" >&2
    exit 1
  fi
  ratio=$(python3 -c "print(f'{$sb / $sa:.3f}')")
  ratios+=("$ratio")
  echo "round $r: A (core $ca) $sa, B (core $cb) $sb M samples/s, B / A $ratio"
done
python3 -c "import statistics, sys; v = [float(x) for x in sys.argv[1:]]; print(f'median B / A over {len(v)} rounds: {statistics.median(v):.3f} (min {min(v):.3f}, max {max(v):.3f})')" "${ratios[@]}"
