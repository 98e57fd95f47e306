#!/usr/bin/env bash
# Links of training chains on a bare GPU machine (JAX, no MuJoCo/MJX/Brax; the wheel kit in .whl/,
# see gpu_wheels.sh), one process per pair, all pairs at once on the one GPU:
#   bash benchmarks/gpu_train.sh SECONDS PAIR[:RESUME.npz|:new] ...
# Each pair runs one chain link (regrind-train --continue) with its recipe
# (stages/{env,train}/configs/<pair>.yaml) from runs/<pair>/{reference.npz,scene.xml}: it continues
# ${OUT:-runs/train}/<pair>/policy.npz where a previous link left it (a second call on a machine
# that kept that folder; a lent machine re-sent the tree for each call may not), else resumes
# RESUME.npz, else checkpoints/<pair>/policy.npz (committed; ../checkpoints from .clean/), else
# starts from scratch (PAIR:new starts a new chain from scratch whatever is committed), and stops at the first evaluation
# after SECONDS of training. The run lands in ${OUT:-runs/train}/<pair>/ (policy.npz,
# train_state.npz, metrics.jsonl, training.png, train.log) with record.json (card, wall time,
# command, the compilation cache's entries before and after the link; train.log keeps every link's
# output, record.json is the last link's). With PACK=DIR,
# each pair's folder is also written to DIR as <pair>.tar.aa, .ab, ... (15 MB pieces: what a remote GPU
# machine can hand back is limited in size; `cat <pair>.tar.* | tar x`), and the compilation cache
# (JAX_COMPILATION_CACHE_DIR) as jax_cache.tar.aa, ... where it is at most 30 MB.
set -euo pipefail
cd "$(dirname "$0")/.."
source benchmarks/gpu_env.sh
secs=$1
shift
out_root=${OUT:-runs/train}
pids=()
for spec in "$@"; do
  pair=${spec%%:*}
  resume=""
  [[ $spec == *:* ]] && resume=${spec#*:}
  fresh=""
  [[ $resume == new ]] && { fresh=1; resume=""; }
  # without RESUME, a chain continues from its committed checkpoint (checkpoints/<pair>/, beside
  # .clean/ or in this checkout) where there is one: a lent machine starts bare
  for ckpt in ../checkpoints/$pair/policy.npz checkpoints/$pair/policy.npz; do
    [[ -z $resume && -z $fresh && -f $ckpt ]] && resume=$ckpt
  done
  out="$out_root/$pair"
  mkdir -p "$out"
  # a committed checkpoint keeps its training state in pieces (land_link.sh): on a machine where
  # this pair's folder is empty, the checkpoint is put back together there (bundle, whole state,
  # metrics.jsonl, train.log), so the link continues it in place and the chain's metrics and plot
  # keep every earlier link's rows (a --resume of another folder would start them afresh)
  ckdir=${resume%/*}
  if [[ -n $resume && ! -f $out/policy.npz && ! -f $ckdir/train_state.npz ]] \
     && compgen -G "$ckdir/train_state.npz.part*" >/dev/null; then
    cp "$resume" "$out/policy.npz"
    cat "$ckdir"/train_state.npz.part* > "$out/train_state.npz"
    for f in metrics.jsonl train.log; do [[ -f $ckdir/$f ]] && cp "$ckdir/$f" "$out/$f"; done
    resume=""
  fi
  cmd=(python3 -m stages.train.cli "runs/$pair/reference.npz" --scene "runs/$pair/scene.xml" --out "$out"
       --max-walltime "$secs" --continue ${resume:+--resume "$resume"})
  (
    t0=$(date +%s)
    # the compilation cache's entries before and after: none new means every program was a hit
    cache_before=$( (find "$JAX_COMPILATION_CACHE_DIR" -maxdepth 1 -name '*-cache' 2>/dev/null || true) | wc -l)
    rc=0
    "${cmd[@]}" >>"$out/train.log" 2>&1 || rc=$?  # (set -e would end the subshell before the record)
    cache_after=$( (find "$JAX_COMPILATION_CACHE_DIR" -maxdepth 1 -name '*-cache' 2>/dev/null || true) | wc -l)
    python3 benchmarks/run_record.py "$out/record.json" "$rc" "$t0" "${cmd[*]}" "$cache_before" "$cache_after"
  ) &
  pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
for spec in "$@"; do
  pair=${spec%%:*}
  tail -n 4 "$out_root/$pair/train.log"
  if [[ -n ${PACK:-} ]]; then
    mkdir -p "$PACK"
    tar cf - -C "$out_root" "$pair" | split -b 15M - "$PACK/$pair.tar."
  fi
done
# the compiled programs come back too (where they fit: at most 30 MB), so that the next fresh
# machine of the same card can be handed them (carry .gpu/jax_cache; land_link.sh unpacks it there)
# instead of compiling again (scissors-leap chain 5's link handed its predecessor's programs
# reached its first evaluation at 81 s, the others at 124 and 196 s). Only the programs (the cache
# folder's *-cache entries) are packed, not XLA's per-fusion autotuning results beside them, which
# gpu_aside.sh drops before the next call anyway: with them the two WUJI pairs' first link left
# 32 MB and nothing came back; one WUJI pair's programs are 7.7 MB
cache=${JAX_COMPILATION_CACHE_DIR:-}
if [[ -n ${PACK:-} && -d $cache ]]; then
  name=$(basename "$cache")
  mapfile -t entries < <(cd "$cache/.." && find "$name" -maxdepth 1 -type f -name '*-cache' | sort)
  if (( ${#entries[@]} == 0 )); then
    echo "jax cache: no programs in $cache; nothing packed" >&2
  else
    size=$( (cd "$cache/.." && du -cm "${entries[@]}") | awk '$2 == "total" {print $1}')
    if (( size <= 30 )); then
      mkdir -p "$PACK"
      tar cf - -C "$cache/.." "${entries[@]}" | split -b 15M - "$PACK/jax_cache.tar."
    else
      echo "jax cache: ${size} MB of programs, over the 30 MB that may come back; not packed" >&2
    fi
  fi
fi
exit $status
