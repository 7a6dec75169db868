# Set-up on a fresh machine: `make demo` (main job) and `make test` (tests).
# Both build .venv first, from the lock file: torch==2.13.0 (CPU wheel) is installed
# pinned before anything else, since an unpinned torch requirement pulls a multi-GB CUDA
# build; then the package with every dependency held at the version in requirements.lock.
# `make lock` re-resolves the newest versions pyproject.toml allows and rewrites the lock.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
TORCH := torch==2.13.0
PIP := pip==26.3.1

.PHONY: venv sysdeps demo test lint docs bench lock clean

venv: $(STAMP)

$(STAMP): pyproject.toml $(LOCK)
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet $(PIP)
	$(BIN)/pip install --quiet $(TORCH)
	PIP_CONSTRAINT=$(abspath $(LOCK)) $(BIN)/pip install --quiet -c $(LOCK) -e '.[dev]'
	$(BIN)/pip check
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/stplan demo

# Debian packages the tests drive: chromium (the HTML report rendered in a real browser,
# tests/analysis/test_report_browser.py) and xvfb (sumo-gui under a virtual display).
# Installed with apt-get only when missing (CI starts clean and runs as root); silent when
# they are there. Not root: through sudo if there is one.
SYSDEPS := chromium xvfb
sysdeps:
	@missing=; for p in $(SYSDEPS); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'install ok installed' || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  sudo=; [ "$$(id -u)" = 0 ] || sudo=sudo; \
	  echo "installing Debian packages:$$missing"; \
	  $$sudo apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$sudo apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	fi

# The suite on this CPU's own torch kernels, then the torch-dependent tests again under
# the AVX2 and the plain (no-SIMD) kernels: a test that holds on one kernel only fails here.
test: sysdeps $(STAMP) lint
	$(BIN)/python -m pytest -q
	ATEN_CPU_CAPABILITY=avx2 $(BIN)/python -m pytest -q -m torch -p no:cacheprovider
	ATEN_CPU_CAPABILITY=default $(BIN)/python -m pytest -q -m torch -p no:cacheprovider

lint: $(STAMP)
	$(BIN)/ruff check --quiet stplan sumo_bridge analysis benchmarks tests

# Generated documentation: the scenario reference from the schema in sumo_bridge/scenario_tables.py
# (tests/sumo_bridge/test_scenario_reference.py fails when it is out of date).
docs: $(STAMP)
	$(BIN)/stplan scenario --schema --format md > docs/scenario.md.tmp || { rm -f docs/scenario.md.tmp; exit 1; }
	mv docs/scenario.md.tmp docs/scenario.md

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

lock:
	rm -rf .lock-venv
	$(PY) -m venv .lock-venv
	.lock-venv/bin/pip install --quiet $(PIP)
	.lock-venv/bin/pip install --quiet $(TORCH)
	.lock-venv/bin/pip install --quiet -e '.[dev]' setuptools wheel
	{ echo "# Exact versions installed by 'make venv' (made by 'make lock' on Python $$($(PY) -c 'import platform; print(platform.python_version())')); edit pyproject.toml, not this file."; \
	  .lock-venv/bin/pip freeze --all --exclude-editable | grep -v '^#' | sed 's/+cpu$$//'; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)
	rm -rf .lock-venv

clean:
	rm -rf $(VENV) .lock-venv build *.egg-info
