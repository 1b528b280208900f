# Both entry points create/refresh .venv from the pinned requirements, then run.
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint venv clean interfaces

venv: $(STAMP)

$(STAMP): requirements.txt requirements-nodeps.txt requirements-dev.txt setup.py
	@# open3d's import needs Debian's libusb-1.0-0
	@dpkg -s libusb-1.0-0 >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq libusb-1.0-0)
	@# a fresh .venv takes ~4.5 GB (torch, open3d, ...); pip's own "No space left on device" comes minutes in
	@free_kb=$$(df -Pk . | awk 'NR==2 {print $$4}'); test "$$free_kb" -ge 5000000 || \
	  { echo "make venv: $$((free_kb / 1024)) MB free here; a fresh .venv needs about 5 GB (clear space, then re-run)"; \
	    test -x $(VPY) || exit 1; }
	@test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	$(VPY) -m pip install -q --no-deps -r requirements-nodeps.txt
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	@# colcon beside the venv, not in it (it pins setuptools<80): PYTHONPATH=$(VENV)/colcon $(VPY) -m colcon build
	$(VPY) -m pip install -q --upgrade --target $(VENV)/colcon -r requirements-dev.txt
	@# tf2_msgs for the vendors' /tf (the wheels lack it); optional: the project runs without it
	@$(MAKE) --no-print-directory interfaces || echo "make venv: tf2_msgs not built (see above); /tf is not read"
	@touch $(STAMP)

interfaces:
	interfaces/build.sh $(VENV)

demo: $(STAMP)
	$(VENV)/bin/vtdp demo --out demo_out

test: $(STAMP)
	$(VPY) -m ruff check .
	@# both cores (pytest-xdist; a file's tests stay in one worker, so module fixtures run once); the slowest 25 listed
	$(VPY) -m pytest -q -n 2 --dist loadfile --durations=25 tests

lint: $(STAMP)
	$(VPY) -m ruff check .

clean:
	rm -rf $(VENV) demo_out build *.egg-info
