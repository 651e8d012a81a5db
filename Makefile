# One entry point for users and CI. Every target creates .venv if it is missing.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
# torch is installed first (here: the CPU build on this disk; override with TORCH=...),
# so the `rl` extra's range is already satisfied and pip pulls no other build.
TORCH   ?= torch==2.13.0
PIP     := $(BIN)/pip --disable-pip-version-check -q

.PHONY: all test lint demo bench install clean

all: test

$(BIN)/python:
	$(PY) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(PIP) install --upgrade pip
	$(PIP) install "$(TORCH)"
	$(PIP) install -e ".[dev,rl,fea,ray,parquet]"
	touch $@

install: $(VENV)/.installed

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: install lint
	$(BIN)/pytest -n 2 tests

# The main job: the shipped cycles and presets, then every reference policy (and the
# shipped agents) on UDDS and HWFET through the env, with figures in results/.
DEMO_POLICIES ?= rule,ecms,aecms,dp,ppo:agents/pretrained/ppo_eecvt_udds.zip,sac:agents/pretrained/sac_eecvt_udds.zip

demo: install
	$(BIN)/hevgym demo
	$(BIN)/hevgym compare --env EECVT-UDDS-v0 --vehicle sedan-ch3 --cycles udds,hwfet \
		--policies $(DEMO_POLICIES) --json results/demo.json --csv results/demo.csv \
		--plots results/

bench: install
	$(BIN)/python scripts/bench.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
