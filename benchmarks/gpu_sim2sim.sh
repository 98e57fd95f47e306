#!/usr/bin/env bash
# The retraining step of `make sim2sim` on a bare GPU machine (the wheel kit in .whl/, see
# gpu_wheels.sh): fine-tune the pair's committed chain checkpoint (checkpoints/<pair>/, exactly:
# optimiser, normaliser and envs continue) in the identified scene with the pair's recipe and
# sysid's overrides on top, for SECONDS of training and EXTRA more env steps at most:
#   bash benchmarks/gpu_sim2sim.sh SECONDS PAIR [EXTRA [MORE.yaml ...]]
# (MORE: further --env-config files after sysid's, e.g. stages/env/configs/fine_tune/friction_shared.yaml)
# It reads runs/<pair>/reference.npz and runs/<pair>/sim2sim/{scene_sysid.xml,sysid_env.yaml}
# (gpu_checkout.sh PAIR puts the reference in .clean/; `regrind-sysid apply` on .clean's physics-only
# scene writes the other two) and writes ${OUT:-runs/train}/<pair>-sim2sim/ (policy.npz,
# metrics.jsonl, training.png, train.log, record.json); with PACK=DIR also DIR/<pair>-sim2sim.tar.*.
set -euo pipefail
cd "$(dirname "$0")/.."
[[ $# -ge 2 ]] || { echo "usage: bash benchmarks/gpu_sim2sim.sh SECONDS PAIR [EXTRA [MORE.yaml ...]]" >&2; exit 2; }
secs=$1 pair=$2 extra=${3:-40000000}
shift $(( $# < 3 ? $# : 3 ))
more=()
for f in "$@"; do [[ -f $f ]] || { echo "$f: missing" >&2; exit 2; }; more+=(--env-config "$f"); done
source benchmarks/gpu_env.sh
s2s=runs/$pair/sim2sim
for f in runs/$pair/reference.npz $s2s/scene_sysid.xml $s2s/sysid_env.yaml; do
  [[ -f $f ]] || { echo "$f: missing" >&2; exit 2; }
done
ckdir=""
for d in ../checkpoints/$pair checkpoints/$pair; do [[ -z $ckdir && -f $d/policy.npz ]] && ckdir=$d; done
[[ -n $ckdir ]] || { echo "checkpoints/$pair/policy.npz: missing (the chain to fine-tune)" >&2; exit 2; }
# the committed training state is in pieces (land_link.sh): put it back beside a copy of the bundle
from=$(mktemp -d)
cp "$ckdir/policy.npz" "$from/policy.npz"
cat "$ckdir"/train_state.npz.part* > "$from/train_state.npz"
steps=$(python3 -c 'import sys; from stages.common.policy import read_policy
print(int(read_policy(sys.argv[1]).meta["env_steps"]))' "$from/policy.npz")
out=${OUT:-runs/train}/$pair-sim2sim
mkdir -p "$out"
recipe=stages/env/configs/$pair.yaml
[[ -f $recipe ]] || recipe=""  # (a pair without a recipe trains with the defaults)
cmd=(python3 -m stages.train.cli "runs/$pair/reference.npz" --scene "$s2s/scene_sysid.xml"
     ${recipe:+--env-config "$recipe"} --env-config "$s2s/sysid_env.yaml" "${more[@]}" --resume "$from/policy.npz"
     --out "$out" --num-timesteps $((steps + extra)) --max-walltime "$secs" --force)
t0=$(date +%s)
rc=0
"${cmd[@]}" >>"$out/train.log" 2>&1 || rc=$?
python3 benchmarks/run_record.py "$out/record.json" "$rc" "$t0" "${cmd[*]}"
tail -n 4 "$out/train.log"
if [[ -n ${PACK:-} ]]; then
  mkdir -p "$PACK"
  tar cf - -C "$(dirname "$out")" "$(basename "$out")" | split -b 15M - "$PACK/$pair-sim2sim.tar."
fi
exit $rc
