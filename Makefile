# Two commands for a newcomer: `make demo` and `make test`. Both create .venv
# and install the toolkit (pinned by constraints.txt) if that has not happened.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint install bench clean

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

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports --no-cache
	$(BIN)/python -m pytest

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

clean:
	rm -rf $(VENV) outputs runs .pytest_cache .ruff_cache
