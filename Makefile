# Two commands do all the set-up on a fresh Debian/Ubuntu machine:
#   make run    - the main job: the ground station (TUI) with the simulated vehicle and demo site;
#                 without a terminal (CI, a pipe) the same flow runs headless as the end-to-end demo
#   make test   - the whole test suite (what CI runs)
#   make test-fast - the edit-test loop: no flights, no SfM, nothing slow (the markers in pyproject.toml)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run demo tui test test-fast setup clean

run: $(STAMP)
	@if [ -t 0 ] && [ -t 1 ]; then $(VENV)/bin/uvrsab tui --sim; \
	else echo "make run: no terminal, running the headless end-to-end demo (uvrsab demo)"; $(VENV)/bin/uvrsab demo; fi

demo: $(STAMP)
	$(VENV)/bin/uvrsab demo

tui: $(STAMP)
	$(VENV)/bin/uvrsab tui --sim

test: $(STAMP)
	$(PY) -m pytest -q

FAST := not slow and not flight and not sfm

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "$(FAST)"

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

clean:
	rm -rf $(VENV) build *.egg-info
