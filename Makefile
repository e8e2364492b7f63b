# ddct-gym: `make run` and `make test` set everything up on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Shipped policies: the baselines, plus every agent folder under agents/pretrained/.
RUN_POLICIES := --policy paper --policy ramp $(foreach d,$(wildcard agents/pretrained/*/config.json),--policy $(dir $(d)))

.PHONY: install run demo test bench lint clean

# torch first, pinned exactly: this machine serves a CPU build of 2.13.0 from disk,
# anything else pulls a multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# The main job: every shipped policy on the paper, standard and robust suites -> out/eval/report.md
run: $(STAMP)
	$(PY) evaluate.py $(RUN_POLICIES) --suite paper,standard,robust --front --out out/eval

demo: $(STAMP)
	$(PY) -m ddct_gym.demo --out out/demo

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/bench_driveline.py
	$(PY) benchmarks/bench_env.py

lint: $(STAMP)
	$(PY) -m ruff check .

clean:
	rm -rf $(VENV) out *.egg-info
