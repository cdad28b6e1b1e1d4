# coafp: two commands on a fresh machine: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

DOCS    ?= docs/api

.PHONY: test demo bench venv clean docs browser lint

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test,dask,docs]'
	rm -f $(VENV)/.installed-*; touch $@

venv: $(STAMP)

# the 3D view's test renders it in headless Chromium (Debian's `chromium`): installed here when missing and
# we are root (CI: a fresh Debian machine); SKIP_BROWSER=1 skips this step (the test then skips itself)
browser:
	@if [ -n "$(SKIP_BROWSER)" ] || command -v chromium >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing chromium for the 3D view's browser test"; \
		apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium >/dev/null; \
	else echo "note: no chromium and not root: the 3D view's browser test will be skipped"; fi

# the suite on both cores (pytest-xdist; a file's tests stay on one worker, so module fixtures are built once)
TEST_WORKERS ?= 2

# the packages' lint and types (configured in pyproject.toml), part of `make test`
PACKAGES := kinematics constraints planner experiments

lint: $(STAMP)
	$(VPY) -m ruff check $(PACKAGES)
	$(VPY) -m mypy $(PACKAGES)

test: $(STAMP) browser lint
	$(VPY) -m pytest -n $(TEST_WORKERS) --dist loadfile

# API documentation from the docstrings (pdoc), with the guide pages of docs/*.md -> $(DOCS)/index.html
docs: $(STAMP)
	$(VPY) docs/build.py $(DOCS)

demo: $(STAMP)
	$(VPY) -m planner.cli demo -o out/demo

bench: $(STAMP)
	for f in benchmarks/bench_*.py benchmarks/nlp_scaling.py benchmarks/online_step.py; do \
		echo "== $$f"; $(VPY) $$f || exit 1; done

clean:
	rm -rf out results .pytest_cache .mypy_cache .ruff_cache $(DOCS)
