# foamsim: `make demo` renders the default Bubble Show, `make test` runs the tests.
# Both build their own virtual environment first, so a fresh clone needs nothing else.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench gallery blender references clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,farm]'
	touch $(STAMP)

demo: $(STAMP)
	@mkdir -p out
	$(BIN)/foamsim render -o out/bubble-show.mp4
	@echo "wrote out/bubble-show.mp4"

# the Khronos glTF-Validator for the export tests, where npm is (.ci/run makes sure)
tools/node_modules/.installed: tools/package.json tools/package-lock.json
	@if command -v npm >/dev/null; then npm ci --silent --prefix tools && touch $@; \
	else echo "npm not found: the glTF validator tests will be skipped"; fi

test: $(STAMP) tools/node_modules/.installed
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[test,farm,bench]'
	$(BIN)/foamsim bench --markdown docs/bench.md --plots docs/bench --csv docs/bench --readme README.md

gallery: $(STAMP)
	$(BIN)/python tools/make_gallery.py

# the README's picture of the cube show imported in Blender (headless, Workbench)
blender: $(STAMP)
	@mkdir -p out
	$(BIN)/foamsim export -o out/bubble-show-cube.glb
	blender -b --factory-startup --python tools/blender_import.py -- out/bubble-show-cube.glb \
		$(CURDIR)/docs/gallery/blender-cube.png 100

references: $(STAMP)
	$(BIN)/python tools/make_references.py

cubemaps: $(STAMP)
	$(BIN)/python tools/make_cubemap.py

clean:
	rm -rf $(VENV) out build *.egg-info
