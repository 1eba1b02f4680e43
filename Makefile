# foamsim: `make demo` renders the default Bubble Show, `make test` runs the tests.
# Both build their own virtual environment first, so a fresh clone needs nothing else.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench gallery references clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,farm]'
	touch $(STAMP)

demo: $(STAMP)
	@mkdir -p out
	$(BIN)/foamsim render -o out/bubble-show.mp4
	@echo "wrote out/bubble-show.mp4"

test: $(STAMP)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[test,farm,bench]'
	$(BIN)/foamsim bench --markdown docs/bench.md --plots docs/bench --csv docs/bench --readme README.md

gallery: $(STAMP)
	$(BIN)/python tools/make_gallery.py

references: $(STAMP)
	$(BIN)/python tools/make_references.py

cubemaps: $(STAMP)
	$(BIN)/python tools/make_cubemap.py

clean:
	rm -rf $(VENV) out build *.egg-info
