# regrind pipeline: `make all TASK=<task> HAND=<hand>` (stages/tasks/<task>.py, assets/hands/<hand>/) builds runs/<task>-<hand>/
# Each target is an artifact file, so make rebuilds exactly what is out of date.
TASK ?= scissors
HAND ?= leap
SEED ?= 0
RUN := runs/$(TASK)-$(HAND)
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# stage options a user may override, e.g. make all RETARGET_OPTS="--method ik"
SYNTH_OPTS ?=
INGEST_OPTS ?=
TRIANGULATE_OPTS ?= --smooth savgol
RETARGET_OPTS ?=
AUGMENT_OPTS ?=

# the pair's policy trains, is evaluated and deployed on the reference with its open-loop feedforward
# (reference_ff.npz, below) where its env recipe says `feedforward: {train_on: true}`
# (stages/env/configs/<task>-<hand>.yaml; regrind-train refuses it a reference without one), and
# then `all` builds that one too
FF_TRAIN := $(shell sh stages/env/trains_on_feedforward.sh $(TASK)-$(HAND) && echo yes)

# stages that exist in this checkout; `all` builds what they produce
have = $(wildcard stages/$(1)/cli.py)
ALL_TARGETS := $(if $(call have,synth),$(RUN)/capture/capture.json) \
               $(if $(call have,ingest),$(RUN)/demo.mcap) \
               $(if $(call have,triangulate),$(RUN)/demo3d.mcap) \
               $(if $(call have,scene),$(RUN)/scene.xml) \
               $(if $(call have,retarget),$(RUN)/reference.npz) \
               $(if $(call have,augment),$(RUN)/augment.npz) \
               $(if $(FF_TRAIN),$(RUN)/reference_ff.npz)

SRC = $(shell find stages schemas assets -type f \( -name '*.py' -o -name '*.json' -o -name '*.yaml' -o -name '*.xml' \) 2>/dev/null)
# a stage depends on its own modules, the shared ones and the task scripts (stages/tasks: the synthetic
# motions, phase detection and success rules)
stage_src = $(wildcard stages/$(1)/*.py) $(wildcard stages/common/*.py stages/common/*/*.py stages/tasks/*.py)

.PHONY: all setup test test-fast lint bench bench-gpu clean help
all: $(ALL_TARGETS)
	@echo "built $(RUN): $(notdir $(ALL_TARGETS))"

help:
	@echo "make setup                          create $(VENV) and install regrind with its test and wuji extras"
	@echo "make all TASK=scissors HAND=leap    run every stage that exists for one task-hand pair"
	@echo "make test                           the test suite"
	@echo "make lint                           ruff"
	@echo "make bench                          CPU benchmarks (tables + JSON in benchmarks/results/)"
	@echo "make render TASK=scissors HAND=leap runs/<task>-<hand>/reference.mp4 + .png (RENDER_OPTS=\"--track\")"
	@echo "make bench-gpu                      MJX physics and env throughput (on a GPU machine)"
	@echo "make feedforward                    the reference with an open-loop feedforward -> runs/<task>-<hand>/reference_ff.npz"
	@echo "make train TASK=scissors HAND=leap  residual PPO (GPU) as a chain of TRAIN_LINK_S-second links -> runs/<task>-<hand>/policy/"
	@echo "make train-link                     one link of that chain (TRAIN_FROM=checkpoint.npz to start from one)"
	@echo "make evaluate / make replay         the policy / TRAIN_REF's targets alone (no policy) in N env episodes -> evaluation.json / replay.json"
	@echo "make deploy-sim                     the policy through regrind-deploy's sim backend -> deploy_sim.mcap (DEPLOY_OPTS=...)"
	@echo "make sim2sim                        success under a hidden gap before/after sysid-informed retraining (needs a policy)"

# the environment: every target that runs a tool needs it, so `make all` and `make test` set it
# up first on a fresh machine (the stamp is written once the install has finished)
STAMP := $(VENV)/.regrind-setup
setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	$(BIN)/python -m pip install -e '.[test,wuji]'
	touch $@

$(ALL_TARGETS) $(RUN)/reference.mp4 $(RUN)/reference_ff.npz $(RUN)/policy/policy.npz $(RUN)/evaluation.json $(RUN)/replay.json: | $(STAMP)
# a stage puts its outputs in place whole (renamed from a temporary file), so a target that changed
# under a Ctrl-C is complete: make must not delete it (it deleted capture/capture.json from the
# capture folder synth had just swapped in, and the next synth refused that folder)
.PRECIOUS: $(ALL_TARGETS) $(RUN)/reference.mp4 $(RUN)/reference_ff.npz $(RUN)/policy/policy.npz $(RUN)/evaluation.json $(RUN)/replay.json
test test-fast lint bench bench-gpu: | $(STAMP)

# the pair is checked before any stage runs (the registry's rule: a task is a module
# stages/tasks/<task>.py, a hand a folder assets/hands/<hand>/ with a hand.yaml)
KNOWN_TASKS := $(or $(filter-out _%,$(basename $(notdir $(wildcard stages/tasks/*.py)))),$(notdir $(wildcard assets/objects/*)))
KNOWN_HANDS := $(patsubst assets/hands/%/hand.yaml,%,$(wildcard assets/hands/*/hand.yaml))
ifneq ($(filter all render feedforward train evaluate replay,$(or $(MAKECMDGOALS),all)),)
ifeq ($(filter $(TASK),$(KNOWN_TASKS)),)
$(error error: TASK=$(TASK) is not a task; expected one of: $(KNOWN_TASKS))
endif
ifeq ($(filter $(HAND),$(KNOWN_HANDS)),)
$(error error: HAND=$(HAND) is not a hand; expected one of: $(KNOWN_HANDS) (a folder assets/hands/<hand>/ with a hand.yaml))
endif
endif

$(RUN)/capture/capture.json: $(call stage_src,synth)
	$(BIN)/regrind-synth --task $(TASK) --seed $(SEED) --out $(RUN)/capture --force $(SYNTH_OPTS)

$(RUN)/demo.mcap: $(RUN)/capture/capture.json $(call stage_src,ingest)
	$(BIN)/regrind-ingest capture $(RUN)/capture --out $@ --force $(INGEST_OPTS)

$(RUN)/demo3d.mcap: $(RUN)/demo.mcap $(call stage_src,triangulate)
	$(BIN)/regrind-triangulate $< --out $@ --seed $(SEED) --force $(TRIANGULATE_OPTS)

$(RUN)/scene.xml: $(call stage_src,scene) $(shell find assets -type f 2>/dev/null)
	$(BIN)/regrind-scene --task $(TASK) --hand $(HAND) --out $@ --force

$(RUN)/reference.npz: $(RUN)/demo3d.mcap $(RUN)/scene.xml $(call stage_src,retarget)
	$(BIN)/regrind-retarget run $< --scene $(RUN)/scene.xml --task $(TASK) --hand $(HAND) --out $@ --force $(RETARGET_OPTS)

$(RUN)/augment.npz: $(RUN)/reference.npz $(call stage_src,augment)
	$(BIN)/regrind-augment $< --out $@ --seed $(SEED) --force $(AUGMENT_OPTS)

# a video + contact sheet of the retargeted reference (not part of `all`)
RENDER_OPTS ?=
.PHONY: render
render: $(RUN)/reference.mp4

$(RUN)/reference.mp4: $(RUN)/reference.npz $(call stage_src,render)
	$(BIN)/regrind-render $< --out $@ --force $(RENDER_OPTS)

# the reference's open-loop feedforward (`regrind-retarget feedforward`, README "An open-loop
# feedforward in the reference"; part of `all` for a pair that trains on it, FF_TRAIN above):
# runs/<task>-<hand>/reference_ff.npz, the reference with target offsets searched in the env's
# physics (the recipe's feedforward section; minutes on CPU). The policy stages below train,
# evaluate and deploy on TRAIN_REF: that one where the recipe trains on it, else reference.npz
# (make train TRAIN_REF=... picks another).
TRAIN_REF ?= $(if $(FF_TRAIN),$(RUN)/reference_ff.npz,$(RUN)/reference.npz)
FEEDFORWARD_OPTS ?=
.PHONY: feedforward
feedforward: $(RUN)/reference_ff.npz

$(RUN)/reference_ff.npz: $(RUN)/reference.npz $(RUN)/scene.xml $(call stage_src,retarget) $(wildcard stages/env/*.py stages/env/configs/$(TASK)-$(HAND).yaml)
	$(BIN)/regrind-retarget feedforward $< --scene $(RUN)/scene.xml --out $@ --seed $(SEED) --force $(FEEDFORWARD_OPTS)

# residual PPO on a GPU (not part of `all`): runs/<task>-<hand>/policy/{policy.npz,metrics.jsonl,training.png},
# trained as a chain of links of TRAIN_LINK_S seconds of training each (one command each: a time
# limit per command, a preempted machine), each continuing the folder's last checkpoint, until the
# recipe's num_timesteps. The first link starts from TRAIN_FROM where given (e.g. a checkpoint
# committed to the repository), else from scratch. `make train-link` runs one link.
TRAIN_OPTS ?=
TRAIN_LINK_S ?= 420
TRAIN_FROM ?=
TRAIN_LINK = $(BIN)/regrind-train $(TRAIN_REF) --scene $(RUN)/scene.xml --out $(RUN)/policy --seed $(SEED) \
	--continue --max-walltime $(TRAIN_LINK_S) $(if $(TRAIN_FROM),--resume $(TRAIN_FROM)) $(TRAIN_OPTS)
CHAIN_DONE = $(BIN)/python -c "import sys; from stages.common.policy import read_policy; \
	sys.exit(0 if read_policy('$(RUN)/policy/policy.npz').meta.get('complete') else 1)" 2>/dev/null
.PHONY: train train-link
train: $(TRAIN_REF) $(RUN)/scene.xml
	until $(CHAIN_DONE); do $(TRAIN_LINK) || exit 1; done

train-link: $(TRAIN_REF) $(RUN)/scene.xml
	$(TRAIN_LINK)

# N episodes in the tracking env: the trained policy (evaluation.json) or TRAIN_REF's targets
# alone, replayed by the PD controllers with no policy (replay.json, runs on CPU: where does the
# reference break?).
# The policy judged: runs/<task>-<hand>/policy/policy.npz if trained here, else the one shipped in
# policies/<task>-<hand>/.
EVAL_OPTS ?=
EVAL_POLICY = $(firstword $(wildcard $(RUN)/policy/policy.npz policies/$(TASK)-$(HAND)/policy.npz) $(RUN)/policy/policy.npz)
.PHONY: evaluate replay
evaluate: $(RUN)/evaluation.json
replay: $(RUN)/replay.json

$(RUN)/evaluation.json: $(EVAL_POLICY) $(TRAIN_REF)
	$(BIN)/regrind-evaluate $(TRAIN_REF) --policy $< --out $@ --seed $(SEED) --force $(EVAL_OPTS)

$(RUN)/replay.json: $(TRAIN_REF) $(RUN)/scene.xml
	$(BIN)/regrind-evaluate $< --zero-residual --out $@ --seed $(SEED) --force $(EVAL_OPTS)

# the trained policy through regrind-deploy's sim backend (CPU, real time); DEPLOY_OPTS="--delay 2 ..."
DEPLOY_OPTS ?=
POLICY ?= $(EVAL_POLICY)
GAP ?= --delay 2 --kp-scale 0.8 --kd-scale 0.8 --friction-scale 0.7
.PHONY: deploy-sim sim2sim
deploy-sim: $(POLICY) $(TRAIN_REF)
	$(BIN)/regrind-deploy run $(POLICY) --reference $(TRAIN_REF) --out $(RUN)/deploy_sim.mcap --force $(DEPLOY_OPTS)

# sim-to-sim transfer: the policy under a hidden gap, sysid from a replay under that gap, retraining
# from the policy with the identified scene and lag range, the new policy under the same gap
S2S := $(RUN)/sim2sim
# more --env-config files for the retraining, after the recipe and sysid's overrides (e.g. a friction range)
S2S_ENV_CONFIG ?=
sim2sim: $(POLICY) $(TRAIN_REF) $(RUN)/scene.xml
	mkdir -p $(S2S)
	$(BIN)/regrind-deploy run $(POLICY) --reference $(TRAIN_REF) --out $(S2S)/before.mcap --force --no-realtime $(GAP)
	$(BIN)/regrind-deploy replay $(TRAIN_REF) --out $(S2S)/replay.mcap --force --no-realtime $(GAP)
	$(BIN)/regrind-sysid fit $(S2S)/replay.mcap --scene $(RUN)/scene.xml --out $(S2S)/sysid.json --force
	$(BIN)/regrind-sysid apply $(S2S)/sysid.json --scene $(RUN)/scene.xml --out $(S2S)/scene_sysid.xml --overrides $(S2S)/sysid_env.yaml --force
	$(BIN)/regrind-train $(TRAIN_REF) --scene $(S2S)/scene_sysid.xml $(foreach f,$(wildcard stages/env/configs/$(TASK)-$(HAND).yaml) $(S2S)/sysid_env.yaml $(S2S_ENV_CONFIG),--env-config $(f)) --resume $(POLICY) --out $(S2S)/policy --seed $(SEED) --force $(TRAIN_OPTS)
	$(BIN)/regrind-deploy run $(S2S)/policy/policy.npz --reference $(TRAIN_REF) --scene $(RUN)/scene.xml --out $(S2S)/after.mcap --force --no-realtime $(GAP)
	$(BIN)/python -c "import sys; from stages.common.artifacts import read_mcap; [print(p, read_mcap(p).meta['summary']) for p in sys.argv[1:]]" $(S2S)/before.mcap $(S2S)/after.mcap

test:
	$(BIN)/python -m pytest -n 2 --dist loadfile -q

lint:
	$(BIN)/ruff check .

test-fast:
	$(BIN)/python -m pytest -q -m "not slow and not mjx"

# CPU benchmarks (tables + JSON under benchmarks/results/); the MJX ones need a GPU: make bench-gpu
CPU_BENCH := benchmarks/bench_triangulate.py benchmarks/bench_retarget.py
bench:
	@for b in $(CPU_BENCH); do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# on a GPU machine: MJX physics and env throughput
# (physics-only scenes under runs/bench/, with each pair's reference.npz where make all built one)
bench-gpu:
	$(BIN)/regrind-scene --all --out-dir runs/bench --no-visual --force
	for p in runs/bench/*/; do r=runs/$$(basename $$p)/reference.npz; [ -f $$r ] && cp $$r $$p || true; done
	$(BIN)/python benchmarks/bench_mjx_physics.py --scenes runs/bench/*/scene.xml
	$(BIN)/python benchmarks/bench_env.py --runs runs/bench

clean:
	rm -rf runs/$(TASK)-$(HAND)
