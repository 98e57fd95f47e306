#!/usr/bin/env bash
# Before a GPU call: move what its links do not read out of the working tree, since a call carries
# at most 64 MiB (the tracked files, .whl/, .clean/ and .gpu/jax_cache together). The committed
# checkpoints of pairs other than PAIR... and the shipped policies go to ${ASIDE:-/tmp/regrind-aside}
# (git shows them deleted meanwhile: commit nothing until they are back), XLA's per-fusion autotuning
# results leave the compilation cache (the programs stay), and the size the call would carry is printed.
#   bash benchmarks/gpu_aside.sh PAIR ...     # e.g. scissors-wuji screwdriver-wuji
#   bash benchmarks/gpu_aside.sh --back       # after the call (and land_link.sh): put them back
set -euo pipefail
cd "$(dirname "$0")/.."
aside=${ASIDE:-/tmp/regrind-aside}
[[ $# -gt 0 ]] || { echo "usage: bash benchmarks/gpu_aside.sh PAIR ... | --back" >&2; exit 2; }
if [[ $1 == --back ]]; then
  [[ -d $aside ]] || { echo "$aside: nothing set aside" >&2; exit 2; }
  for d in "$aside"/checkpoints/* "$aside"/policies; do
    [[ -e $d ]] || continue
    rel=${d#"$aside"/}
    [[ -e $rel ]] && { echo "$rel: exists; left $d where it is" >&2; continue; }
    mkdir -p "$(dirname "$rel")"
    mv "$d" "$rel"
  done
  rmdir "$aside/checkpoints" "$aside" 2>/dev/null || true
  git status --short -- checkpoints policies | head
  exit 0
fi
mkdir -p "$aside/checkpoints"
for d in checkpoints/*/; do
  pair=$(basename "$d")
  keep=""
  for p in "$@"; do [[ $p == "$pair" ]] && keep=1; done
  [[ -n $keep ]] || mv "checkpoints/$pair" "$aside/checkpoints/"
done
[[ -d policies ]] && mv policies "$aside/"
rm -rf .gpu/jax_cache/xla_gpu_per_fusion_autotune_cache_dir
# (the tracked files still here: git lists the ones set aside too)
bytes=$( (git ls-files -z | xargs -0 du -cb 2>/dev/null || true) | awk '$2 == "total" {t += $1} END {print t + 0}')
for d in .whl .clean .gpu/jax_cache; do
  if [[ -e $d ]]; then bytes=$((bytes + $(du -sb "$d" | cut -f1))); fi
done
echo "set aside in $aside: $(ls "$aside/checkpoints" | tr '\n' ' ')policies; a call would carry $((bytes / 1048576)) MiB of 64"
# a call over the limit is refused: say so here, where it costs no device time (two WUJI pairs'
# committed checkpoints, 18 MB each, the wheels and the checkout came to 74 MiB: one pair a call)
if (( bytes > 64 * 1048576 )); then
  echo "over the 64 MiB a call carries: fewer pairs a call (each committed checkpoint is ~17 MB), then --back" >&2
  exit 3
fi
