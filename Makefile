# quadadrc: the two set-up commands are `make demo` (install, run the paper's simulation,
# write figures and the index table) and `make test` (everything CI checks).
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEPS := pyproject.toml setup.py src/quadadrc/_build_core.py $(wildcard core/src/*.c core/include/quadadrc/*.h)

.PHONY: install demo test test-c test-arm test-py bench clean

$(STAMP): $(DEPS)
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e ".[test]"
	@touch $@

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/quadadrc simulate scenarios/paper-sim.toml --controller all

# C unit tests (strict C99 host build), the single-precision build, the Cortex-M4F
# compile check, then the Python tests.
test: test-c test-arm test-py

test-c:
	$(MAKE) -C core test
	$(MAKE) -C core float

test-arm:
	@command -v arm-none-eabi-gcc >/dev/null 2>&1 || { \
	  echo "arm-none-eabi-gcc missing: installing gcc-arm-none-eabi and libnewlib-arm-none-eabi"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q gcc-arm-none-eabi libnewlib-arm-none-eabi >/dev/null || \
	  { DEBIAN_FRONTEND=noninteractive $$SUDO apt-get update -q >/dev/null && \
	    DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q gcc-arm-none-eabi libnewlib-arm-none-eabi >/dev/null; } || \
	  { echo "could not install the ARM cross compiler (need apt-get and root)"; exit 1; }; }
	$(MAKE) -C core arm

test-py: $(STAMP)
	$(VPY) -m pytest -q

bench: $(STAMP)
	$(VPY) benchmarks/bench_core.py

clean:
	$(MAKE) -C core clean
	rm -rf $(VENV) build src/quadadrc/_core*.so src/*.egg-info
