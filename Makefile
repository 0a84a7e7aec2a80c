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

# Two workers: the real-clock tests on one (in turn), the rest beside them (tests/conftest.py).
test: $(STAMP)
	$(VPY) -m pytest -q -n 2 --dist loadgroup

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
