# Facet-0 Cell. `make run` and `make test` work on a fresh machine: each creates .venv when missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Headless camera rendering unless another GL back-end is named; mujoco takes an empty MUJOCO_GL as GLFW (a display).
ifeq ($(strip $(MUJOCO_GL)),)
override MUJOCO_GL := egl
endif
export MUJOCO_GL
export PYTHONUNBUFFERED := 1

.PHONY: install run lint test test-quick bench check demos takeover train train-state dagger train-ablations refine evaluate clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): $(PY) setup.cfg pyproject.toml
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

# The policy `make run` runs, by name (facet0_policy/presets.py; `make run POLICY=align CHECKPOINT=DIR`).
POLICY ?= scripted
CHECKPOINT ?=
# lockstep: the nine nodes on sim time, right on any machine; MODE=realtime paces them to the wall clock,
# which needs a machine that holds the 200 Hz chain (docs/runtime.md).
MODE ?= lockstep
run: $(STAMP)
	$(VENV)/bin/facet0 run --task ram --trials 1 --mode $(MODE) --policy $(POLICY)$(if $(CHECKPOINT), --checkpoint $(CHECKPOINT))

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: $(STAMP) lint
	$(PY) -m pytest -q

test-quick: $(STAMP)
	$(PY) -m pytest -q -m 'not slow'

bench: $(STAMP)
	$(PY) -m bench

check: $(STAMP)
	$(VENV)/bin/facet0 cell check --task all --trials 20 --seed 0 --jobs 2

# The demonstration set the learned policies train on (docs/data.md): DEMO_EPISODES per task, seeds from 0
# (evaluation seeds start at 100000), 20 % recovery episodes, then the dataset built from the bags, every tick
# labelled with the expert's plan for its recorded state (--labels plan).
# Resumable: rerun after an interruption. Neither folder goes into git.
DEMOS ?= data/demos
DATASET ?= data/dataset
DEMO_EPISODES ?= 240
JOBS ?= 2
demos: $(STAMP)
	$(VENV)/bin/facet0 demos record --task all --episodes $(DEMO_EPISODES) --seed 0 --perturb 0.2 --jobs $(JOBS) -o $(DEMOS)
	$(VENV)/bin/facet0 dataset build $(DEMOS) -o $(DATASET) --labels plan
	$(VENV)/bin/facet0 dataset info $(DATASET)

# DAgger-style takeover episodes (docs/data.md): the shipped learned policy TAKEOVER_POLICY drives in windows of
# each episode, the expert takes over after each; seeds from 20000, then the dataset rebuilt from both folders.
TAKEOVER ?= data/takeover
TAKEOVER_EPISODES ?= 40
TAKEOVER_POLICY ?= align
takeover: $(STAMP)
	$(VENV)/bin/facet0 demos record --task all --episodes $(TAKEOVER_EPISODES) --seed 20000 --takeover $(TAKEOVER_POLICY) --jobs $(JOBS) -o $(TAKEOVER)
	$(VENV)/bin/facet0 dataset build $(DEMOS) $(TAKEOVER) -o $(DATASET)
	$(VENV)/bin/facet0 dataset info $(DATASET)

# The learned policies (docs/policy.md): each model trained from $(DATASET) into $(TRAIN_RUNS)/NAME (rerun to
# resume), then its checkpoint copied into the package (facet0_policy/checkpoints/NAME), where --policy finds it.
# `make train` builds the shipped pair (align) in the two stages it shipped from: pooled statistics first, then
# per-row from those weights (about 2 h 30 min on one core); `make train-ablations` the two controls of the
# evaluation and the joint model at their budget (joint_scratch, not shipped).
TRAIN_RUNS ?= runs/train
TRAIN_DEVICE ?= cpu
ABLATION_STEPS ?= 6000  # the ablations' budget (params/train/*_only_coarse.yaml, *_input_coarse.yaml)
CHECKPOINTS := facet0_policy/checkpoints
define train_run
	$(VENV)/bin/facet0 train $(1) --dataset $(DATASET) --config params/train/$(2).yaml -o $(TRAIN_RUNS)/$(3) --device $(TRAIN_DEVICE) $(4)
endef
define train_model
	$(call train_run,$(1),$(2),$(2),$(3))
	rm -rf $(CHECKPOINTS)/$(2) && mkdir -p $(CHECKPOINTS) && cp -r $(TRAIN_RUNS)/$(2)/checkpoint $(CHECKPOINTS)/$(2)
endef
train: $(STAMP)
	$(call train_run,coarse,align_coarse_stage1,align_coarse_stage1)
	$(call train_model,coarse,align_coarse,--init $(TRAIN_RUNS)/align_coarse_stage1/checkpoint)
	$(call train_run,refinement,align_refine_stage1,align_refine_stage1)
	$(call train_model,refinement,align_refine,--init $(TRAIN_RUNS)/align_refine_stage1/checkpoint)

# The privileged-state student (docs/policy.md, `--policy state`): the coarse policy on the privileged scene features,
# trained from $(DATASET) (plan labels: `make demos`) into $(TRAIN_RUNS)/state_coarse, then shipped; then rounds of
# DAgger from it ($(DAGGER_RUNS): its table, and each round's checkpoint). An upper bound, never the default policy.
DAGGER_RUNS ?= runs/dagger/state
DAGGER_ROUNDS ?= 3
DAGGER_EPISODES ?= 20
train-state: $(STAMP)
	$(call train_model,coarse,state_coarse)

dagger: $(STAMP)
	$(VENV)/bin/facet0 dagger --policy state --task all --rounds $(DAGGER_ROUNDS) --episodes $(DAGGER_EPISODES) \
		--beta 0.5 --demos $(DEMOS) $(if $(wildcard $(DATASET)/dataset.json),--dataset $(DATASET)) --eval-trials 20 \
		--jobs $(JOBS) -o $(DAGGER_RUNS)

train-ablations: $(STAMP)
	$(call train_model,coarse,action_only_coarse)
	$(call train_model,coarse,wrench_input_coarse)
	$(call train_run,coarse,align_coarse,joint_scratch,--steps $(ABLATION_STEPS))

# Value-guided refinement (docs/refinement.md): one round of supervised rollouts of the shipped `align`, shared by the
# method and its two baselines on the same rollouts, each refined into $(REFINE_RUNS)/VARIANT and evaluated on
# REFINE_EVAL trials per task, then the refined coarse checkpoints copied into the package (rl_coarse,
# rl_awr_coarse, rl_vision_critic_coarse: the presets rl, rl-awr, rl-vision-critic). Resumable; about 2 h on 2 cores.
ROLLOUTS ?= data/rollouts
REFINE_RUNS ?= runs/refine
REFINE_EPISODES ?= 16
REFINE_EVAL ?= 10
REFINE_SEED := 50000
refine: $(STAMP)
	$(VENV)/bin/facet0 rollouts collect --policy align --task all --episodes $(REFINE_EPISODES) --seed $(REFINE_SEED) \
		--intervene --timeout 30 --jobs $(JOBS) -o $(ROLLOUTS)/round0
	for variant in credit awr vision-critic; do \
		mkdir -p $(REFINE_RUNS)/$$variant/round_0 && ln -sfn $(abspath $(ROLLOUTS))/round0 $(REFINE_RUNS)/$$variant/round_0/rollouts && \
		$(VENV)/bin/facet0 refine --policy align --task all --rounds 1 --episodes $(REFINE_EPISODES) --seed $(REFINE_SEED) \
			--timeout 30 --variant $$variant --eval-trials $(REFINE_EVAL) --jobs $(JOBS) -o $(REFINE_RUNS)/$$variant || exit 1; \
	done
	for pair in credit:rl_coarse awr:rl_awr_coarse vision-critic:rl_vision_critic_coarse; do \
		rm -rf $(CHECKPOINTS)/$${pair#*:} && cp -r $(REFINE_RUNS)/$${pair%%:*}/round_0/policy/checkpoint $(CHECKPOINTS)/$${pair#*:}; \
	done

# The evaluation table of docs/policy.md: every policy on held-out seeds (from 100000), resumable.
evaluate: $(STAMP)
	$(VENV)/bin/facet0 cell evaluate --jobs $(JOBS) -o runs/eval

clean:
	rm -rf $(VENV) *.egg-info
