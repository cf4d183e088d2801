# stereocalib: `make demo` runs the main job, `make test` the tests. Both set up .venv from nothing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The core install alone (`pip install .`: no PyTorch) with pytest, for the inference tests that must run without it.
CORE_VENV := .venv-core
CORE_STAMP := $(CORE_VENV)/.installed
# pip into the venv $(1), with this machine's harmless 'Location ... is ignored' index warnings filtered out.
pip_in = bash -o pipefail -c '"$$0" "$$@" 2>&1 | { grep -v "is ignored" || true; }' $(1)/bin/pip install -q
PIP = $(call pip_in,$(VENV))

.PHONY: venv demo test test-core lint bench clean

$(STAMP): pyproject.toml requirements-pin.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(PIP) -r requirements-pin.txt
	$(PIP) -c requirements-pin.txt -e '.[train,bench,onnx,pretrained,demo,test]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/stereocalib demo

test: $(STAMP)
	$(BIN)/ruff check
	$(BIN)/ruff format --check
	# One thread per test worker: two workers with torch's default of one thread per core oversubscribe the cores
	# and made the training tests 2-4x slower.
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadfile
	$(MAKE) test-core

$(CORE_STAMP): pyproject.toml
	test -x $(CORE_VENV)/bin/python || $(PY) -m venv $(CORE_VENV)
	$(call pip_in,$(CORE_VENV)) . pytest hypothesis
	touch $(CORE_STAMP)

# The inference tests (tests/conftest.py's CORE_TESTS) in the core install: a torch import creeping into inference
# fails here. The working tree is reinstalled as a wheel first (its code and package data, model.onnx included).
test-core: $(CORE_STAMP)
	$(call pip_in,$(CORE_VENV)) --no-deps --force-reinstall .
	! $(CORE_VENV)/bin/python -c "import torch" 2>/dev/null
	STEREOCALIB_CORE_TESTS=1 OMP_NUM_THREADS=1 $(CORE_VENV)/bin/python -m pytest -q -p no:cacheprovider tests

lint: $(STAMP)
	$(BIN)/ruff check
	$(BIN)/ruff format --check

clean:
	rm -rf $(VENV) $(CORE_VENV) build *.egg-info
