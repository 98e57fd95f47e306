#!/usr/bin/env bash
# Land what GPU links handed back (gpu_train.sh with PACK=$OUT): unpack each pair's folder,
# summarise its links (benchmarks/results/train_link_<pair>_<card>.json, link_record.py) and make
# its last checkpoint the pair's committed one (checkpoints/<pair>/: policy.npz, train_state.npz in
# 4 MB pieces, metrics.jsonl, training.png, record.json, train.log), which the next link resumes on a fresh
# machine; a returned compilation cache goes to .gpu/jax_cache (carry it to the same card).
#   bash benchmarks/land_link.sh FILES_DIR COMMIT PAIR ...
set -euo pipefail
cd "$(dirname "$0")/.."
[[ $# -ge 3 ]] || { echo "usage: bash benchmarks/land_link.sh FILES_DIR COMMIT PAIR ..." >&2; exit 2; }
src=$1 commit=$2
shift 2
py=.venv/bin/python
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for pair in "$@"; do
  compgen -G "$src/$pair.tar.*" >/dev/null || { echo "$src: no $pair.tar.* pieces" >&2; exit 2; }
  cat "$src/$pair".tar.* | tar x -C "$tmp"
  run="$tmp/$pair"
  [[ -f $run/record.json && -f $run/policy.npz ]] || { echo "$src/$pair.tar.*: no record.json or policy.npz" >&2; exit 2; }
  # the commit given must be the one whose code the link ran (record.json's, from the checkout's
  # CHECKOUT): a .clean/ older than HEAD once ran a chain on code without the change it was for
  ran=$($py -c 'import json, sys; print(json.load(open(sys.argv[1])).get("commit", ""))' "$run/record.json")
  if [[ -n $ran && $ran != "$(git rev-parse "$commit")" ]]; then
    echo "$src/$pair.tar.*: the link ran commit ${ran:0:8}'s code, not $commit's (land it with COMMIT $ran)" >&2
    exit 2
  fi
  card=$($py -c 'import json, sys; sys.path.insert(0, "benchmarks"); from results_files import slug
print(slug(json.load(open(sys.argv[1]))["device"]))' "$run/record.json")
  out="benchmarks/results/train_link_${pair//-/_}_$card.json"
  $py benchmarks/link_record.py "$run" --pair "$pair" --commit "$(git rev-parse "$commit")" --out "$out"
  dest="checkpoints/$pair"
  mkdir -p "$dest"
  for f in policy.npz metrics.jsonl training.png record.json; do
    [[ -f $run/$f ]] && cp "$run/$f" "$dest/$f.tmp" && mv "$dest/$f.tmp" "$dest/$f"
  done
  # the training state (~15 MB for 4096 envs) is kept as 4 MB pieces: no tracked file over 5 MB;
  # gpu_train.sh puts them back together before it resumes
  rm -f "$dest"/train_state.npz "$dest"/train_state.npz.part*
  split -b 4M -d -a 2 "$run/train_state.npz" "$dest/train_state.npz.part"
  grep -v '^WARNING' "$run/train.log" > "$dest/train.log" || true  # pip's notes on a reused /tmp/site
  echo "landed $pair: $dest/ and $out"
done
if compgen -G "$src/jax_cache.tar.*" >/dev/null; then
  mkdir -p .gpu
  cat "$src"/jax_cache.tar.* | tar x -C .gpu
  # keep the last link's entries only (written within 8 minutes of the newest: a link compiles in
  # its first minutes, and links are 9-10 minutes apart), its programs and XLA's per-fusion
  # autotuning results alike: the older ones are other cards', pairs' or recipes', and a call's
  # 64 MiB holds the wheels, the checkout and one link's entries (14 MB for one LEAP pair on an
  # H100), not every card's
  newest=$(find .gpu/jax_cache -type f -printf '%T@\n' | sort -n | tail -1)
  if [[ -n $newest ]]; then
    find .gpu/jax_cache -type f -printf '%T@ %p\n' | awk -v n="$newest" '$1 < n - 480 {print $2}' | xargs -r rm -f
  fi
  echo "compilation cache: .gpu/jax_cache ($(du -sh .gpu/jax_cache | cut -f1), the last link's programs)"
fi
