# Social-WM, reproduced: the stage DAG.
#
#   make all                  every stage on PROFILE (default: default)
#   make test                 unit tests + the whole chain on the tiny `test` profile
#   make collect PROFILE=test one stage (and whatever it needs)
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
CORE      := socialwm/__init__.py socialwm/config.py socialwm/pipeline.py socialwm/io.py
SIM_SRC   := $(wildcard socialwm/sim/*.py) socialwm/baselines/route_follower.py

COLLECT   := $(A)/collect/stats.json
ENCODE    := $(A)/encode_cache/manifest.json
TRAIN_WM  := $(A)/train_wm/diagnostic.json

GOALS     := final_position position_subgoal final_image image_subgoal

.PHONY: all test test-unit test-chain bench clean distclean venv help stamps collect encode_cache train_wm \
        eval FORCE
.DEFAULT_GOAL := help

help:
	@echo "make all [PROFILE=test|default|paper]   run every stage that is out of date"
	@echo "make test                                unit tests and the test-profile chain (2 cores, minutes)"
	@echo "make bench                               benchmarks -> reports/\$$PROFILE/bench.md"
	@echo "make collect | encode_cache | train_wm   one stage and its inputs"
	@echo "make eval GOAL=<$(GOALS)>"
	@echo "make clean                               remove artifacts/\$$PROFILE"

all: collect encode_cache train_wm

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
            $(SIM_SRC) $(CORE) $(ST)/collect.params.json | $(VENV_OK)
	$(PY) stages/01_collect.py $(STAGE_ARGS)
collect: $(COLLECT)

$(ENCODE): stages/02_encode_cache.py socialwm/encode_cache.py $(wildcard socialwm/encoders/*.py) \
           $(CORE) $(ST)/encode_cache.params.json $(COLLECT) | $(VENV_OK)
	$(PY) stages/02_encode_cache.py $(STAGE_ARGS)
encode_cache: $(ENCODE)

$(TRAIN_WM): stages/03_train_wm.py $(wildcard socialwm/wm/*.py) socialwm/report/wm.py socialwm/encode_cache.py \
             $(CORE) $(ST)/train_wm.params.json $(ENCODE) | $(VENV_OK)
	$(PY) stages/03_train_wm.py $(STAGE_ARGS)
train_wm: $(TRAIN_WM)

eval:
	@case " $(GOALS) " in *" $(GOAL) "*) ;; *) echo "error: GOAL must be one of: $(GOALS) (got '$(GOAL)')"; exit 2;; esac
	@echo "error: the evaluation stages (05_eval_position, 06_eval_image_subgoal) are not in this checkout yet"; exit 2

# ---- tests and benchmarks -----------------------------------------------------------------
test: $(VENV_OK)
	$(PY) -m pytest -q tests

bench: $(VENV_OK)
	$(PY) -m socialwm.bench $(STAGE_ARGS)

clean:
	rm -rf $(A)

distclean:
	rm -rf $(ARTIFACTS) $(VENV) $(REPORTS)/test

FORCE:
