# Social-WM, reproduced: the stage DAG.
#
#   make all                  every stage on PROFILE (default: default)
#   make test                 unit tests + the whole chain on the tiny `test` profile
#   make collect PROFILE=test one stage (and whatever it needs)
#   make eval GOAL=image_subgoal      rerun one goal setting; make ablation NAME=planners: one ablation
#   make bench                speed benchmarks -> reports/$(PROFILE)/bench.md
#
# A stage reruns when its code, its input artifacts, or its own params section changed
# (DVC-like): `socialwm.pipeline stamps` rewrites artifacts/<profile>/.stamps/<stage>.params.json
# only when that stage's resolved params differ, so an edit to another section leaves it alone.

PROFILE   ?= default
ARTIFACTS ?= artifacts
REPORTS   ?= reports
PARAMS    ?= params.yaml
PYTHON    ?= python3
PIP_ARGS  ?=
VENV      := .venv
PY        := $(VENV)/bin/python
A         := $(ARTIFACTS)/$(PROFILE)
R         := $(REPORTS)/$(PROFILE)
ST        := $(A)/.stamps
STAGE_ARGS = --profile $(PROFILE) --params $(PARAMS) --artifacts $(ARTIFACTS) --reports $(REPORTS)

VENV_OK   := $(VENV)/.installed-$(shell cksum requirements.txt | cut -d' ' -f1)
CORE      := socialwm/__init__.py socialwm/config.py socialwm/schema.py socialwm/pipeline.py socialwm/io.py
SIM_SRC   := $(wildcard socialwm/sim/*.py) socialwm/baselines/route_follower.py
REPORT_CORE := socialwm/report/figures.py socialwm/report/paper.py socialwm/report/paper_numbers.yaml

COLLECT   := $(A)/collect/stats.json
ENCODE    := $(A)/encode_cache/manifest.json
TRAIN_WM  := $(A)/train_wm/diagnostic.json
TRAIN_CVAE := $(A)/train_cvae/summary.json
TRAIN_RL  := $(A)/train_rl/summary.json
EVAL_POS  := $(A)/eval_position/summary.json
EVAL_IMG  := $(A)/eval_image/summary.json
ABLATE    := $(A)/ablations/summary.json
REPORT    := $(A)/report/summary.json
RL_SRC    := $(wildcard socialwm/rl/*.py)
LOC_SRC   := $(wildcard socialwm/localiser/*.py)
EVAL_SRC  := $(wildcard socialwm/eval/*.py) $(RL_SRC) $(LOC_SRC) $(wildcard socialwm/planner/*.py) socialwm/baselines/astar.py \
             socialwm/baselines/orca.py socialwm/baselines/route_follower.py socialwm/metrics.py \
             socialwm/report/eval.py socialwm/report/image_diag.py $(REPORT_CORE) \
             $(wildcard socialwm/cvae/*.py) socialwm/checkpoints.py $(wildcard socialwm/encoders/*.py) socialwm/wm/model.py \
             socialwm/kinematics.py

ABL_SRC   := stages/08_ablations.py socialwm/ablations.py socialwm/report/ablations.py $(wildcard socialwm/diffusion/*.py) \
             $(wildcard socialwm/latent/*.py) socialwm/collect.py socialwm/encode_cache.py socialwm/wm/data.py \
             socialwm/wm/sigreg.py $(EVAL_SRC) $(SIM_SRC)

# the registries' names (socialwm/eval/goals.py, socialwm/ablations.py), kept equal by tests/test_pipeline.py
GOALS     := final_image image_subgoal final_position position_subgoal
ABLATIONS := goals planners realizable_id latent admission yield

.PHONY: all test test-unit test-chain bench clean distclean venv help stamps collect encode_cache train_wm \
        train_cvae train_rl eval_position eval_image eval ablations ablation report bench-planner FORCE
.DEFAULT_GOAL := help

help:
	@echo "make all [PROFILE=test|default|paper]   run every stage that is out of date"
	@echo "make test                                unit tests and the test-profile chain (2 cores, minutes)"
	@echo "make bench                               benchmarks -> reports/\$$PROFILE/bench.md"
	@echo "make lint                                ruff (the rules in ruff.toml)"
	@echo "make bench-planner                       planning-step latency only -> reports/\$$PROFILE/bench_planner.md"
	@echo "make collect | encode_cache | train_wm | train_cvae | train_rl | eval_position | eval_image"
	@echo "                                         one stage and its inputs"
	@echo "make ablations | report                  stage 08 (all ablations) | stage 09 (reports/\$$PROFILE/README.md)"
	@echo "make eval GOAL=<$(GOALS)>"
	@echo "                                         (re)evaluate one goal setting"
	@echo "make ablation NAME=<$(ABLATIONS)>"
	@echo "                                         (re)run one ablation"
	@echo "make clean                               remove artifacts/\$$PROFILE"

# the stages in order: socialwm/sections.py STAGE_SECTIONS (tests/test_pipeline.py checks this file against it)
all: collect encode_cache train_wm train_cvae train_rl eval_position eval_image ablations report

# ---- environment -------------------------------------------------------------------------
$(VENV_OK): requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check $(PIP_ARGS) -r requirements.txt
	@rm -f $(VENV)/.installed-*
	@touch $@

venv: $(VENV_OK)

# ---- params stamps (rewritten only when the stage's sections change) ----------------------
$(ST)/%.params.json: FORCE | $(VENV_OK)
	@$(PY) -m socialwm.pipeline stamps --profile $(PROFILE) --params $(PARAMS) --stage $* --out $(ST)

# ---- stages -------------------------------------------------------------------------------
$(COLLECT): stages/01_collect.py socialwm/collect.py socialwm/calibration.py socialwm/metrics.py socialwm/report/collect.py \
            $(SIM_SRC) $(REPORT_CORE) $(CORE) $(ST)/collect.params.json | $(VENV_OK)
	$(PY) stages/01_collect.py $(STAGE_ARGS)
collect: $(COLLECT)

$(ENCODE): stages/02_encode_cache.py socialwm/encode_cache.py $(wildcard socialwm/encoders/*.py) \
           $(CORE) $(ST)/encode_cache.params.json $(COLLECT) | $(VENV_OK)
	$(PY) stages/02_encode_cache.py $(STAGE_ARGS)
encode_cache: $(ENCODE)

$(TRAIN_WM): stages/03_train_wm.py $(wildcard socialwm/wm/*.py) socialwm/report/wm.py socialwm/encode_cache.py \
             $(REPORT_CORE) $(CORE) $(ST)/train_wm.params.json $(ENCODE) | $(VENV_OK)
	$(PY) stages/03_train_wm.py $(STAGE_ARGS)
train_wm: $(TRAIN_WM)

$(TRAIN_CVAE): stages/04_train_cvae.py $(wildcard socialwm/cvae/*.py) socialwm/checkpoints.py socialwm/report/cvae.py socialwm/wm/model.py socialwm/kinematics.py \
               socialwm/wm/data.py $(LOC_SRC) socialwm/report/localiser.py socialwm/eval/topomap.py $(SIM_SRC) \
               $(REPORT_CORE) $(CORE) $(ST)/train_cvae.params.json $(TRAIN_WM) | $(VENV_OK)
	$(PY) stages/04_train_cvae.py $(STAGE_ARGS)
train_cvae: $(TRAIN_CVAE)

# the learned baselines train on the simulator: params and code only, no earlier artifact
$(TRAIN_RL): stages/05_train_rl.py $(RL_SRC) socialwm/report/rl.py socialwm/report/eval.py $(SIM_SRC) $(REPORT_CORE) \
             $(CORE) $(ST)/train_rl.params.json | $(VENV_OK)
	$(PY) stages/05_train_rl.py $(STAGE_ARGS)
train_rl: $(TRAIN_RL)

$(EVAL_POS): stages/06_eval_position.py $(EVAL_SRC) $(SIM_SRC) $(CORE) $(ST)/eval_position.params.json \
             $(TRAIN_CVAE) $(TRAIN_RL) | $(VENV_OK)
	$(PY) stages/06_eval_position.py $(STAGE_ARGS)
eval_position: $(EVAL_POS)

$(EVAL_IMG): stages/07_eval_image.py $(EVAL_SRC) $(SIM_SRC) $(CORE) $(ST)/eval_image.params.json \
             $(TRAIN_CVAE) | $(VENV_OK)
	$(PY) stages/07_eval_image.py $(STAGE_ARGS)
eval_image: $(EVAL_IMG)

# make eval GOAL=<goal>: (re)run the stage of one goal setting for that goal only; episodes whose logs
# are current are kept, so this replays only what changed.
EVAL_STAGE_final_image      := 07_eval_image
EVAL_STAGE_image_subgoal    := 07_eval_image
EVAL_STAGE_final_position   := 06_eval_position
EVAL_STAGE_position_subgoal := 06_eval_position
ifneq ($(filter eval,$(MAKECMDGOALS)),)
ifeq ($(filter $(GOAL),$(GOALS)),)
$(error GOAL must be one of: $(GOALS) (got '$(GOAL)'); e.g. make eval GOAL=image_subgoal)
endif
endif
eval: $(TRAIN_CVAE) $(TRAIN_RL)
	$(PY) stages/$(EVAL_STAGE_$(GOAL)).py $(STAGE_ARGS) --goal $(GOAL)

$(ABLATE): $(ABL_SRC) $(CORE) $(ST)/ablations.params.json $(EVAL_POS) $(EVAL_IMG) | $(VENV_OK)
	$(PY) stages/08_ablations.py $(STAGE_ARGS)
ablations: $(ABLATE)

ifneq ($(filter ablation,$(MAKECMDGOALS)),)
ifeq ($(filter $(NAME),$(ABLATIONS)),)
$(error NAME must be one of: $(ABLATIONS) (got '$(NAME)'); e.g. make ablation NAME=planners)
endif
endif
ablation: $(EVAL_POS) $(EVAL_IMG)
	$(PY) stages/08_ablations.py $(STAGE_ARGS) --only $(NAME)

$(REPORT): stages/09_report.py $(wildcard socialwm/report/*.py) $(REPORT_CORE) $(CORE) $(ST)/report.params.json \
           socialwm/eval/goals.py \
           socialwm/kinematics.py $(wildcard socialwm/wm/*.py) socialwm/sim/scene.py socialwm/sim/floorplan.py \
           $(TRAIN_RL) $(EVAL_POS) $(EVAL_IMG) $(ABLATE) | $(VENV_OK)
	$(PY) stages/09_report.py $(STAGE_ARGS)
report: $(REPORT)

# ---- tests and benchmarks -----------------------------------------------------------------
test: $(VENV_OK)
	$(PY) -m pytest -q tests

.PHONY: lint
lint: $(VENV_OK)
	$(PY) -m ruff check .

bench: $(VENV_OK)
	$(PY) -m socialwm.bench $(STAGE_ARGS)

bench-planner: $(VENV_OK)
	$(PY) -m socialwm.bench $(STAGE_ARGS) --planner-only

clean:
	rm -rf $(A)

distclean:
	rm -rf $(ARTIFACTS) $(VENV) $(REPORTS)/test

FORCE:
