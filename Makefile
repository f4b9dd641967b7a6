# Two commands do all set-up on a fresh machine:
#   make reproduce   -- create .venv, install, run the paper reproduction (the main job)
#   make test        -- create .venv, install, run the tests
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
# A CPU wheel of torch lies on local disk; install it before anything can pull a CUDA build.
TORCH := torch==2.13.0
WHEELS := $(wildcard /opt/wheels)
FIND_LINKS := $(if $(WHEELS),--find-links $(WHEELS),)
OUT ?= results

.PHONY: reproduce test test-ray benchmark-rl-quick lint bench bench-training clean

# the C core is built by the install; an edit of its sources rebuilds only what changed
# (build_ext keeps its objects in build/: one kernel's edit recompiles that file)
CORE_SOURCES := $(wildcard ftc_gym/_core/*.[ch] ftc_gym/_core/*.pyx)
$(VENV)/.installed: pyproject.toml setup.py
	python3 -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet $(FIND_LINKS) "$(TORCH)"
	$(PIP) install --quiet $(FIND_LINKS) -e ".[rl,zoo,video,dev,ray,tune,peers,replay]"
	touch $@ $(VENV)/.built

$(VENV)/.built: $(VENV)/.installed $(CORE_SOURCES)
	$(PY) setup.py --quiet build_ext --inplace
	touch $@

reproduce: $(VENV)/.built
	$(VENV)/bin/ftc-gym reproduce --out $(OUT)

# pytest-xdist: one worker per core (the Ray tests below stay in one process)
test: $(VENV)/.built
	$(VENV)/bin/pytest -q -m "not ray" -n auto

# the Ray / RLlib integration tests (each starts Ray: ~50 s); CI runs both
test-ray: $(VENV)/.built
	$(VENV)/bin/pytest -q -m ray

# the RL benchmark's quick variant (2 seeds of 8192 steps per family, 10 episodes per
# condition: about a minute); the full one is `ftc-gym benchmark-rl` (about 35 min here)
benchmark-rl-quick: $(VENV)/.built
	$(VENV)/bin/ftc-gym benchmark-rl --quick --out $(OUT)/benchmark_rl_quick --no-progress

lint: $(VENV)/.built
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: $(VENV)/.built
	$(PY) benchmarks/bench_step.py

# PPO training throughput, native vector env vs DummyVecEnv (an estimated 30-40 s, idle)
bench-training: $(VENV)/.built
	$(PY) benchmarks/bench_training.py

clean:
	rm -rf $(VENV) $(OUT)
