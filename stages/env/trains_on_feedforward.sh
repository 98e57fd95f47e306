#!/bin/sh
# Exit 0 where the env recipe of the pair $1 (stages/env/configs/<task>-<hand>.yaml) says
# `feedforward: {train_on: true}`: the Makefile's FF_TRAIN and gpu_checkout.sh's default reference.
# A grep, so that make needs no Python environment to read it (and no '#' in a make function);
# tests/test_bad_input.py checks that it agrees with the recipe loader for every pair.
grep -sqiE '^[^#]*\btrain_on:[[:space:]]*(true|yes|on)\b' "$(dirname "$0")/configs/$1.yaml"
