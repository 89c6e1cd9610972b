# Two commands from a fresh clone: `make demo` and `make test`. Both install into .venv first
# (`make demo` the package, `make test` with its test extra).
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
BASE := $(VENV)/.installed-base
STAMP := $(VENV)/.installed
UV_PIN := uv==0.13.15
UV := $(PY) -m uv

.PHONY: install browser postgres demo test test-fast docs fuzz clean

# the package and what it runs on: enough for `make demo`
$(BASE): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	# torch first, by pip: pip's own configuration may point at a local CPU wheel of exactly this version
	# (FACTS.md); a looser pin would fetch a multi-GB CUDA build. uv comes from PyPI in the same call.
	$(PY) -m pip install --quiet torch==2.13.0 $(UV_PIN)
	# the rest by uv: the same versions pip resolves (torch already satisfied), in seconds rather than
	# pip's 1.5-2 minutes (docs/development.md, "Installing")
	$(UV) pip install --quiet --compile-bytecode --python $(PY) -e .
	touch $(BASE)

# and the test extra (pytest, the Dask and Minari extras, selenium, the docs tools) for `make test` and `make docs`
$(STAMP): $(BASE)
	$(UV) pip install --quiet --compile-bytecode --python $(PY) -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(BASE)
	$(VENV)/bin/rlformulate run configs/lunarlander/state_space.quick.yaml

# Debian's packages for the tests of real components (never a downloaded browser or server build); apt needs root.
# Outside CI a component that cannot be installed is named with what installs it, and its tests skip (listed at the
# end of `make test`); with CI=true the target fails instead: nothing real may skip in CI.
APT_INSTALL = DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 install -y -qq
# $(call unavailable,COMPONENT,PACKAGES,WHO NEEDS IT)
unavailable = { echo "$(1) is not installed, and make could not install it (that needs root and apt-get). Install it with:" >&2; \
	echo "    sudo apt-get install -y $(2)" >&2; \
	case "$${CI:-}" in [Tt]rue|TRUE|1|yes) echo "CI=true: $(3) must not skip in CI" >&2; exit 1;; \
	*) echo "$(3) will skip (make test lists the skips at the end)" >&2;; esac; }
apt_install = [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null && echo "installing Debian's $(1)" && apt-get update -qq && $(APT_INSTALL) $(1) >/dev/null

# chromium and chromedriver for the MLflow UI test (tests/flows/test_mlflow_ui.py)
browser:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
	{ $(call apt_install,chromium chromium-driver); } || \
	$(call unavailable,Chromium,chromium chromium-driver,the MLflow UI test)

# PostgreSQL's server binaries for the compose-stack test (tests/flows/test_stack.py runs initdb and pg_ctl from
# /usr/lib/postgresql/<version>/bin, or from `pg_config --bindir`, as the `postgres` user when root)
postgres:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || test -x "$$(pg_config --bindir 2>/dev/null)/initdb" || \
	{ $(call apt_install,postgresql); } || \
	$(call unavailable,PostgreSQL,postgresql,the compose-stack test)

test: $(STAMP) browser postgres
	$(VENV)/bin/lint-imports  # the architecture contracts in pyproject.toml
	# two workers, one test file each at a time: the suite is about half idle on one (servers, subprocesses);
	# -rfEs: failures, errors and every skip with its reason at the end
	$(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder --durations=15 -rfEs

test-fast: $(STAMP)
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder -m "not slow" -rfEs

# the documentation site (mkdocs.yml, docs/) into site/; --strict: a broken link or a missing page fails
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

# the Hypothesis tests (pytest's `hypothesis` marker) with fresh random inputs, FUZZ_EXAMPLES a test (default 1000:
# about 6,500 inputs over the 7 property tests), one process and one thread; failures are kept in .hypothesis/
# and replayed first next time. CI runs the same tests under the fixed "ci" profile (tests/conftest.py).
fuzz: $(STAMP)
	HYPOTHESIS_PROFILE=fuzz OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m pytest -q -p no:xdist -m hypothesis \
	  --hypothesis-show-statistics tests/

clean:
	rm -rf $(VENV) outputs site
