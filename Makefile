# Two commands do all the set-up on a fresh Debian/Ubuntu machine:
#   make demo   - the end-to-end job on the built-in demo site and simulated vehicle
#   make test   - the whole test suite
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo tui test setup clean

demo: $(STAMP)
	$(VENV)/bin/uvrsab demo

tui: $(STAMP)
	$(VENV)/bin/uvrsab tui --sim

test: $(STAMP)
	$(PY) -m pytest -q

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

clean:
	rm -rf $(VENV) build *.egg-info
