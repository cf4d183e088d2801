# stereocalib: `make demo` runs the main job, `make test` the tests. Both set up .venv from nothing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# pip, with this machine's harmless 'Location ... is ignored' index warnings filtered out.
PIP = bash -o pipefail -c '"$$0" "$$@" 2>&1 | { grep -v "is ignored" || true; }' $(BIN)/pip install -q

.PHONY: venv demo test lint bench clean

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

lint: $(STAMP)
	$(BIN)/ruff check
	$(BIN)/ruff format --check

clean:
	rm -rf $(VENV) build *.egg-info
