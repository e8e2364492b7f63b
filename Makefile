# ddct-gym: `make run` and `make test` set everything up on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Shipped policies: the baselines, plus every agent folder under agents/pretrained/ (launch
# agents, whose config.json names DDCTLaunch-v0, on the launch suites with the launch controller).
AGENT_CONFIGS := $(wildcard agents/pretrained/*/config.json)
LAUNCH_CONFIGS := $(shell grep -l '"DDCTLaunch-v0"' $(AGENT_CONFIGS) /dev/null)
RUN_POLICIES := --policy paper --policy ramp $(foreach d,$(filter-out $(LAUNCH_CONFIGS),$(AGENT_CONFIGS)),--policy $(dir $(d)))
LAUNCH_POLICIES := --policy launch $(foreach d,$(LAUNCH_CONFIGS),--policy $(dir $(d)))

.PHONY: install run demo test test-slow bench lint docs clean

# torch first, pinned exactly: on the benchmark machine (2 cores, no GPU, Python 3.11) the pin
# gets the CPU build of 2.13.0, and any other version would pull a multi-GB CUDA build.
# Elsewhere the pin may be loosened (or a CPU wheel installed first).
# The ray extra is for tests/test_ray.py (Tune sweeps, RLlib); it pins gymnasium to the version Ray supports.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[dev,ray]'
	touch $(STAMP)

install: $(STAMP)

# The main job: every shipped shift policy on the realistic, paper, standard and robust suites
# -> out/eval/report.md, and the launch policies on launch and launch_abuse -> out/eval_launch/report.md
run: $(STAMP)
	$(PY) evaluate.py $(RUN_POLICIES) --suite realistic,paper,standard,robust --front --out out/eval --overwrite
	$(PY) evaluate.py $(LAUNCH_POLICIES) --suite launch,launch_abuse --front --out out/eval_launch --overwrite

demo: $(STAMP)
	$(PY) -m ddct_gym.demo --out out/demo

# ruff, the fast tests, and the strict docs build (about 1 s; broken links or anchors fail it).
test: $(STAMP) docs
	$(PY) -m ruff check .
	$(PY) -m pytest -q

# The slow tests: smoke trainings, Ray Tune and RLlib, the wheel build, long sweeps.
test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	$(PY) benchmarks/bench_driveline.py
	$(PY) benchmarks/bench_env.py

lint: $(STAMP)
	$(PY) -m ruff check .

# The documentation site -> out/site. mkdocs needs the figures under docs/: they are copied
# from where they are drawn into docs/img/ (untracked), so the repository holds each once.
DOC_IMAGES := $(wildcard baselines/figures/*.png benchmarks/figures/*.png analysis/figures/*.png agents/pretrained/*/*.png ddct_gym/figures/*.png)
docs: $(STAMP)
	rm -rf docs/img/baselines docs/img/benchmarks docs/img/analysis docs/img/agents docs/img/ddct_gym
	cp --parents $(DOC_IMAGES) docs/img/
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict -d out/site

clean:
	rm -rf $(VENV) out *.egg-info docs/img/baselines docs/img/benchmarks docs/img/analysis docs/img/agents docs/img/ddct_gym
