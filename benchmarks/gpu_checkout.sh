#!/usr/bin/env bash
# A clean copy of HEAD for a bare GPU machine, in .clean/ (git-ignored), with what the chains read
# and git does not hold: runs/<pair>/reference.npz (from this checkout's runs/, `make all`: its
# reference_ff.npz where the pair's recipe trains on that, else its reference.npz; or the file
# PAIR:REFERENCE names) and a physics-only runs/<pair>/scene.xml (built here: the full scene names
# meshes by this machine's paths, and a WUJI scene needs the vendor package, which the wheel kit lacks):
#   bash benchmarks/gpu_checkout.sh PAIR[:REFERENCE.npz] ...
# It links .clean/.whl to .whl/ (gpu_wheels.sh); carry .whl and .clean and run
# benchmarks/gpu_train.sh from .clean/. Remake it after every commit a link is to run.
set -euo pipefail
cd "$(dirname "$0")/.."
[[ $# -gt 0 ]] || { echo "usage: bash benchmarks/gpu_checkout.sh PAIR[:REFERENCE.npz] ..." >&2; exit 2; }
# a pair's reference: the one with its feedforward where its recipe trains on that (the
# Makefile's FF_TRAIN), else make all's; PAIR:REFERENCE names another
ref_of() {
  local pair=${1%%:*}
  if [[ $1 == *:* ]]; then echo "${1#*:}"
  elif sh stages/env/trains_on_feedforward.sh "$pair"; then echo "runs/$pair/reference_ff.npz"
  else echo "runs/$pair/reference.npz"; fi
}
for spec in "$@"; do
  pair=${spec%%:*}
  ref=$(ref_of "$spec")
  [[ -f $ref ]] || { echo "$ref: missing (make all TASK=${pair%-*} HAND=${pair#*-})" >&2; exit 2; }
done
rm -rf .clean
mkdir .clean
# committed chain checkpoints (checkpoints/<pair>/) already travel with the checkout beside .clean/:
# a link resumes one as PAIR:../checkpoints/<pair>/policy.npz instead of sending it twice; the
# shipped policies, the tests and the results' plots stay behind too (a call carries 64 MiB in
# all, and the links read none of them)
git archive HEAD -- . ':!checkpoints' ':!policies' ':!tests' ':!benchmarks/results/*.png' | tar -x -C .clean
# the commit whose code the links run: their record.json says it, and land_link.sh checks it
git rev-parse HEAD > .clean/CHECKOUT
pairs=()
for spec in "$@"; do
  pair=${spec%%:*}
  ref=$(ref_of "$spec")
  mkdir -p ".clean/runs/$pair"
  # the links read runs/<pair>/reference.npz, whatever file it came from (record.json keeps its sha256)
  cp "$ref" ".clean/runs/$pair/reference.npz"
  (cd .clean && ../.venv/bin/python -m stages.scene.cli --task "${pair%-*}" --hand "${pair#*-}" --no-visual \
     --out "runs/$pair/scene.xml" --force)
  pairs+=("$pair ($ref)")
done
ln -sfn ../.whl .clean/.whl
echo ".clean: $(git rev-parse --short HEAD) with ${pairs[*]}"
