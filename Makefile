# The two set-up commands are `make demo` and `make test`; both create .venv on first use.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed

.PHONY: demo test lint bench clean console

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VPY) -m firmware_host run --config configs/sim.toml --path O --out runs/

# The loop and the operator console on the simulated bench: open the URL it prints.
console: $(STAMP)
	$(VPY) -m firmware_host console --config configs/sim.toml --port 8080 --out runs/

# Two workers on two cores: the real-clock tests on one, in turn, the rest beside them, the
# longest groups first (tests/conftest.py). Three workers are faster once the suite's CPU came
# down (88.9 s against 101.3 s, same session, quiet): the third fills the real-clock worker's
# waits. But the first fresh clone at three failed the real-clock stage budgets (track p99
# 2.21 ms > 2.0 on the ticks the OS left alone): two memory-heavy workers beside the loop slow
# its tick through the shared caches, which no scheduler figure shows and the machine watch
# cannot set aside. A test a busy machine can fail is a defect: two workers it is.
# Bytecode is written (PYTHONDONTWRITEBYTECODE emptied): each worker and each process a test
# starts would otherwise compile every module and rewrite every test module's asserts anew
# (a worker's collection: 6.4 s of CPU without the cache, 2.1 s with it, here).
test: $(STAMP)
	PYTHONDONTWRITEBYTECODE= $(VPY) -m pytest -q -n 2 --dist loadgroup

lint: $(STAMP)
	$(VPY) -m ruff check .
	$(VPY) -m ruff format --check .

# The benchmark also wants OpenCV's contrib trackers (KCF, CSRT): the `bench` extra pins the
# contrib wheel to the same version as the main one, which it then replaces in place.
bench: $(STAMP)
	$(VPY) -m pip install --quiet -e '.[dev,bench]'
	$(VPY) -m tools.bench_tracker --frames 1000 --out runs/bench

clean:
	rm -rf $(VENV) runs .pytest_cache
