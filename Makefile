# coafp: two commands on a fresh machine: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: test demo bench venv clean

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test,dask]'
	rm -f $(VENV)/.installed-*; touch $@

venv: $(STAMP)

test: $(STAMP)
	$(VPY) -m pytest

demo: $(STAMP)
	$(VPY) -m planner.cli demo -o out/demo

bench: $(STAMP)
	for f in benchmarks/bench_*.py benchmarks/nlp_scaling.py benchmarks/online_step.py; do \
		echo "== $$f"; $(VPY) $$f || exit 1; done

clean:
	rm -rf out results .pytest_cache
