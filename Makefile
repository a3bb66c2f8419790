# The two commands: `make run` (the main job on the built-in default, twice: the refit loop,
# motion_control/run_refit.py) and `make test`.
# Both create or reuse .venv (pinned), build msg_defs into it and install the project first.
PY := .venv/bin/python

.PHONY: setup run test bench clean

setup:
	@./tools/setup_venv.sh

run: setup
	.venv/bin/motion-control run --refit

test: setup
	$(PY) -m pytest -q test

bench: setup
	$(PY) benchmarks/run_all.py

clean:
	rm -rf build install log runs .pytest_cache .hypothesis
