VENV ?= .venv
PY = $(VENV)/bin/python

.PHONY: venv demo verify test bench clean

venv: $(VENV)/.installed

$(VENV)/.installed: setup.py
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e ".[ros,test]"
	touch $@

DEMO = out/demo

# the main job: a whole 2 mm/s insertion of the default scenario (200 Hz poses, retract at
# 8 mm/s) replayed through the cutting node over DDS; prints the PQRST features and writes
# $(DEMO)/replay/force_curve.png
demo: venv
	rm -rf $(DEMO)
	mkdir -p $(DEMO)
	$(PY) -m corneal_cut_sim make-bags --out $(DEMO)/bags --velocities-mm-s 2 --rate-hz 200 --retract-mm-s 8
	$(PY) -m corneal_cut_sim replay $(DEMO)/bags/insertion_2mm_s --out $(DEMO)/replay --fast --bag-scenario

# the FE core's verification problem (uniaxial tension against Eq. 1)
verify: venv
	$(PY) -m corneal_cut_sim demo

# two test processes (each with its own DDS domain), whole modules in collection order: the twin
# experiments' two modules (collected first, test/conftest.py) start at once, one on each, and
# the rest of the suite fills in after them
test: venv
	$(PY) -m pytest -q -n 2 --dist loadscope --no-loadscope-reorder

bench: venv
	$(PY) -m corneal_cut_sim bench

clean:
	rm -rf build/ install/ log/ .pytest_cache/ *.egg-info/ out/
	find . -path ./$(VENV) -prune -o \( -name __pycache__ -o -name "*.nbi" -o -name "*.nbc" \) -print0 | xargs -0 rm -rf
