# quadadrc: the two set-up commands are `make demo` (install, run the paper's simulation,
# write figures and the index table) and `make test` (everything CI checks).
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEPS := pyproject.toml setup.py src/quadadrc/_build_core.py $(wildcard core/src/*.c core/include/quadadrc/*.h)

.PHONY: install demo test test-c test-arm test-mcu mcu-report test-py bench clean

$(STAMP): $(DEPS)
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e ".[test]"
	@# bytecode for the package once (the editable install compiles none, and with
	@# PYTHONDONTWRITEBYTECODE every test's subprocess would compile it again)
	$(VPY) -m compileall -q src/quadadrc
	@touch $@

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/quadadrc simulate scenarios/paper-sim.toml --controller all

# C unit tests (strict C99 host build, then again in single precision), the Cortex-M4F
# compile check, the Cortex-M4F image under QEMU, then the Python tests (which compare
# the emulated MCU's closed loop with the double build: tests/test_mcu_qemu.py).
test: test-c test-arm test-mcu test-py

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

# The bare-metal image (core/mcu/) on QEMU's mps2-an386 (Cortex-M4 with FPU): the C unit
# tests in float, the paper closed loop, the firmware example; then the resource report.
# Installs qemu-system-arm with apt-get when missing; skips, saying why, without apt.
test-mcu: test-arm $(STAMP)
	@command -v qemu-system-arm >/dev/null 2>&1 || { \
	  if ! command -v apt-get >/dev/null 2>&1; then \
	    echo "SKIP test-mcu: qemu-system-arm is missing and apt-get is unavailable to install it"; exit 0; fi; \
	  echo "qemu-system-arm missing: installing qemu-system-arm"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q qemu-system-arm >/dev/null || \
	  { DEBIAN_FRONTEND=noninteractive $$SUDO apt-get update -q >/dev/null && \
	    DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q qemu-system-arm >/dev/null; } || \
	  { echo "could not install qemu-system-arm (need apt-get and root)"; exit 1; }; }; \
	if command -v qemu-system-arm >/dev/null 2>&1; then \
	  $(MAKE) -C core mcu-run mcu-report PYTHON=$(abspath $(VPY)); fi

# code size, static RAM, stack depth and instructions per outer-loop step on the M4F
mcu-report: test-arm $(STAMP)
	$(MAKE) -C core mcu-report PYTHON=$(abspath $(VPY))

test-py: $(STAMP)
	$(VPY) -m pytest -q

bench: $(STAMP)
	$(VPY) benchmarks/bench_core.py

clean:
	$(MAKE) -C core clean
	rm -rf $(VENV) build src/quadadrc/_core*.so src/*.egg-info
