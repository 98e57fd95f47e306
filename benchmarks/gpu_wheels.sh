#!/usr/bin/env bash
# Fill .whl/ (git-ignored) with what a bare GPU image (JAX, flax, optax; no registry) lacks: the
# shared wheel kit (MuJoCo, MJX, Brax; ../shared/gpu/prepare.sh) plus the pure-Python pieces that
# regrind's artifact layer and stage CLIs import (jsonschema and its dependencies, click, PyYAML) for cp312 manylinux.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -x ../shared/gpu/prepare.sh ]; then ../shared/gpu/prepare.sh; fi
mkdir -p .whl
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux2014_x86_64 -d .whl \
  jsonschema==4.26.0 jsonschema-specifications==2025.9.1 referencing==0.37.0 rpds-py==2026.9.1 attrs==26.1.0 \
  click==8.5.1 PyYAML==6.0.4
# MuJoCo's viewer (mujoco-studio) and the OpenGL bindings are 12 of the kit's 31 MB; training,
# evaluation and the physics-only scene never import them (import mujoco loads neither), and what
# travels to the GPU machine (the wheels, the checkout and the checkpoints it resumes) has a size limit
rm -f .whl/mujoco_studio-*.whl .whl/pyopengl-*.whl
ls .whl
