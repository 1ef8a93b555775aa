# Two commands for a newcomer: `make demo` and `make test`. Both create .venv
# and install the toolkit (pinned by constraints.txt) if that has not happened.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# test processes (pytest-xdist); in `make test` a test file runs in one process, so its module fixtures
# are built once; the slow tests spread test by test, but the site tests share one build (one xdist group)
JOBS ?= 2
PYTEST := $(BIN)/python -m pytest -n $(JOBS)
# the docs extra, installed once on top of the test install (make docs, make test-slow); defined before the
# rules that name it, since make expands a prerequisite when it reads the rule
DOCS_STAMP := $(VENV)/.docs-installed

.PHONY: demo test test-slow lint install bench results results-bench results-robustness clean docs

$(STAMP): pyproject.toml constraints.txt
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip -q
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/arl demo --out outputs/demo

lint: $(STAMP)
	$(BIN)/ruff check .

# the fast tests: everything but the learning runs and the tutorials end to end (marked slow)
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports --no-cache
	$(PYTEST) --dist loadfile -m "not slow"

# the slow tests: short training runs over several seeds, every tutorial in --quick mode as a script and as a
# notebook, and the documentation site built and loaded in headless Chromium (it needs the docs extra)
test-slow: $(DOCS_STAMP)
	$(PYTEST) --dist loadgroup -m slow

# The documentation site in build/site (open build/site/index.html): the README, every tutorial run as a
# notebook in quick mode with its outputs and pictures, the paper-to-code map, the glossary, the pitfalls,
# the problem set, the results and an API reference from the docstrings; mkdocs --strict, so a broken link
# fails the build. Executed notebooks are reused while newer than their tutorial (build/notebooks).
$(DOCS_STAMP): $(STAMP) pyproject.toml constraints.txt
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[docs]"
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/python docs/build_site.py

bench: $(STAMP)
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[bench]"
	$(BIN)/arl bench all

# The README's replays, one small GIF per stage (docs/replay_2d.gif, docs/replay_3d.gif, < 1 MB each):
# PPO+SMDP+MPC trained 40k steps in 2D (the demo's quick check), lifted to 3D and trained 2k steps there
# (arl promote), each replayed on the first blocker scene of its stage's held-out suite (suites/README.md).
.PHONY: gifs
GIF_RUNS := outputs/gifs
gifs: $(STAMP)
	test -f $(GIF_RUNS)/run_2d/checkpoints/latest.pt || $(BIN)/arl train --stage 2d --algo ppo-smdp-mpc \
		--preset quick --timesteps 40000 --seed 0 --out $(GIF_RUNS)/run_2d
	test -f $(GIF_RUNS)/run_3d/checkpoints/latest.pt || $(BIN)/arl promote $(GIF_RUNS)/run_2d \
		--out $(GIF_RUNS)/run_3d --timesteps 2048
	$(BIN)/arl replay $(GIF_RUNS)/run_2d --suite suites/heldout_2d.json --scenario blocker-01 \
		--size 360x360 --out docs/replay_2d.gif
	$(BIN)/arl replay $(GIF_RUNS)/run_3d --suite suites/heldout_3d.json --scenario blocker-01 \
		--size 360x360 --out docs/replay_3d.gif

# Every results file under docs/results/ and the shipped checkpoints' records, then the documents'
# tables filled from them (python -m arl.shared.experiments.readme --write). Each comparison runs in
# outputs/results/NAME (resumable: run `make results` again after an interruption) and keeps its
# table, figure and results.json; the comparisons take hours on two cores, results-bench minutes.
RESULTS := docs/results
define compare
	$(BIN)/arl compare $(3) --out outputs/results/$(2)
	cp outputs/results/$(2)/table.md $(RESULTS)/$(1).md
	cp outputs/results/$(2)/comparison.png $(RESULTS)/$(1).png
	cp outputs/results/$(2)/results.json $(RESULTS)/$(1).json
endef
# the standard comparisons train each learner once per seed and evaluate it on both held-out suites
STANDARD = --preset standard --seeds 0 1 2 --methods ppo-smdp-mpc mpc greedy planner

results: results-bench results-robustness
	$(call compare,compare_standard_2d,standard_2d,--stage 2d $(STANDARD) --suite suites/heldout_2d.json)
	$(call compare,compare_standard_wide_2d,standard_2d,--stage 2d $(STANDARD) --suite suites/heldout_wide_2d.json)
	$(call compare,compare_standard_3d,standard_3d,--stage 3d $(STANDARD) --suite suites/heldout_3d.json)
	$(call compare,compare_standard_wide_3d,standard_3d,--stage 3d $(STANDARD) --suite suites/heldout_wide_3d.json)
	$(call compare,compare_quick_2d,quick_2d,--stage 2d --preset quick --seeds 0 1 2 --methods ppo ppo-smdp ppo-smdp-mpc mpc greedy)
	$(BIN)/python -m arl.shared.experiments.shipped --record
	$(BIN)/python -m arl.shared.experiments.readme --write

# the robustness sweeps of the shipped hybrids (docs/results/robustness_{2d,3d}.md and .png), three draws
# of every perturbed level; resumable like the comparisons
define robustness
	$(BIN)/arl robustness $(2) --draws 3 --out outputs/results/$(1)
	cp outputs/results/$(1)/table.md $(RESULTS)/$(1).md
	cp outputs/results/$(1)/robustness.png $(RESULTS)/$(1).png
endef
results-robustness: $(STAMP)
	$(call robustness,robustness_2d,--stage 2d --controllers mpc ppo-smdp-mpc greedy planner \
		--checkpoint checkpoints/standard_2d_ppo-smdp-mpc_s0.pt --levels none mild moderate harsh)
	$(call robustness,robustness_3d,--stage 3d --controllers mpc ppo-smdp-mpc \
		--checkpoint checkpoints/standard_3d_ppo-smdp-mpc_s0.pt --levels none moderate harsh)
	$(call robustness,robustness_wide_2d,--stage 2d --controllers mpc ppo-smdp-mpc --suite suites/heldout_wide_2d.json \
		--checkpoint checkpoints/standard_2d_ppo-smdp-mpc_s0.pt --levels none moderate)
	$(call robustness,robustness_wide_3d,--stage 3d --controllers mpc ppo-smdp-mpc --suite suites/heldout_wide_3d.json \
		--checkpoint checkpoints/standard_3d_ppo-smdp-mpc_s0.pt --levels none moderate)

# the speed figures of the README (each benchmark reports medians; run them on an otherwise idle machine)
results-bench: $(STAMP)
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[bench]"
	$(BIN)/arl bench env --json $(RESULTS)/bench_env.json
	$(BIN)/arl bench mpc --horizons 10 --json $(RESULTS)/bench_mpc.json
	$(BIN)/arl bench hybrid --stage 2d --json $(RESULTS)/bench_hybrid_2d.json
	$(BIN)/arl bench hybrid --stage 3d --json $(RESULTS)/bench_hybrid_3d.json
	$(BIN)/arl bench cores --json $(RESULTS)/bench_cores.json
	$(BIN)/arl bench throughput --json $(RESULTS)/bench_throughput.json
	$(BIN)/python -m arl.shared.experiments.readme --write

clean:
	rm -rf $(VENV) outputs runs .pytest_cache .ruff_cache
