# Two commands from a fresh clone: `make demo` and `make test`. Both install into .venv first.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install browser demo test test-fast fuzz clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first: the CPU wheel of exactly this version is on local disk (FACTS.md)
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rlformulate run configs/lunarlander/state_space.quick.yaml

# Debian's chromium and chromedriver for the MLflow UI test (never a downloaded browser); apt needs root
browser:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
	{ [ "$$(id -u)" = 0 ] && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	  chromium chromium-driver >/dev/null; } || echo "chromium could not be installed: the browser test will skip"

test: $(STAMP) browser
	$(VENV)/bin/lint-imports  # the architecture contracts in pyproject.toml
	# two workers, one test file each at a time: the suite is about half idle on one (servers, subprocesses)
	$(PY) -m pytest -q -n 2 --dist loadfile --durations=15

test-fast: $(STAMP)
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not slow"

# the Hypothesis tests (pytest's `hypothesis` marker) with fresh random inputs, FUZZ_EXAMPLES a test (default 1000:
# about 6,500 inputs over the 7 property tests), one process and one thread; failures are kept in .hypothesis/
# and replayed first next time. CI runs the same tests under the fixed "ci" profile (tests/conftest.py).
fuzz: $(STAMP)
	HYPOTHESIS_PROFILE=fuzz OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m pytest -q -p no:xdist -m hypothesis \
	  --hypothesis-show-statistics tests/

clean:
	rm -rf $(VENV) outputs
