# HumanSDF Bench. `make demo` and `make test` install into .venv first when it is missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
DEMO_OUT := data
# The demo's dataset: its directory is named by the protocol version (generators/__init__.py).
DEMO_DATA := $(DEMO_OUT)/synthetic/1.7.0
# The demo cuts each timing figure after 1 s (never below 3 timed runs); the leaderboard's records
# use evaluate's default of 10 s.
DEMO_TIMING := --time-budget 1

.PHONY: install lock demo test test-all bench clean

# Every dependency comes from requirements.lock, each version pinned and each file checked by its sha256 (torch
# is its CPU build: an unpinned torch pulls a multi-GB CUDA build); then the project itself, with no dependency.
$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .

install: $(PY)

# requirements.lock again from pyproject.toml and requirements.in (after a dependency changes there).
lock: $(PY)
	$(PY) -m pip install --quiet pip-tools==7.7.0
	$(PY) -m piptools compile --quiet --generate-hashes --allow-unsafe --extra dev --strip-extras --no-emit-index-url \
		--no-emit-find-links -o requirements.lock pyproject.toml requirements.in

demo: $(PY)
	$(PY) cli.py generate --dataset synthetic --out $(DEMO_OUT) --workers 2
	$(PY) cli.py validate --data $(DEMO_DATA)
	$(PY) cli.py show --data $(DEMO_DATA) --out $(DEMO_DATA)/samples.png
	$(PY) cli.py evaluate --method all --data $(DEMO_DATA) --sizes 1000,20000 $(DEMO_TIMING) --out $(DEMO_OUT)/results \
		--draw-dir $(DEMO_OUT)/draws --workers 2
	$(PY) cli.py leaderboard --results $(DEMO_OUT)/results --data $(DEMO_DATA) $(DEMO_OUT)/draws --out $(DEMO_OUT)/leaderboard
	@echo "picture: $(DEMO_DATA)/samples.png; result records: $(DEMO_OUT)/results/"
	@echo "leaderboard: $(DEMO_OUT)/leaderboard/index.html (opens offline) and $(DEMO_OUT)/leaderboard/LEADERBOARD.md"

# The fast tier: units and small integrations, every module touched, the tests marked slow left out. test-all: every
# test (what CI runs). Both in two processes (pytest-xdist), a test file in one. pytest exits 5 when it collects no
# test: that is not a failure of the suite.
PYTEST := $(PY) -m pytest -q -n 2 --dist loadfile
test: $(PY)
	$(PYTEST) -m "not slow"; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

test-all: $(PY)
	$(PYTEST); rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

bench: $(PY)
	$(PY) cli.py bench gt --out $(DEMO_OUT)/bench_gt.json
	$(PY) cli.py bench posefilm --data $(DEMO_DATA) --sizes 1000,20000 --out $(DEMO_OUT)/bench_posefilm.json

clean:
	rm -rf $(VENV) .cache .pytest_cache
