# quadadrc numeric core: static library, C unit tests, the Cortex-M4F compile check and
# the Cortex-M4F test image run under QEMU (mcu/).
# Every core/src/*.c is part of the library; every core/tests/test_*.c is a test program.
CC ?= cc
BUILD ?= build
CFLAGS ?= -O2
WARN = -std=c99 -Wall -Wextra -Werror -pedantic -Wshadow
INC = -Iinclude
SRCS = $(sort $(wildcard src/*.c))
OBJS = $(patsubst src/%.c,$(BUILD)/obj/%.o,$(SRCS))
TESTS = $(patsubst tests/%.c,$(BUILD)/tests/%,$(sort $(wildcard tests/test_*.c)))
ARM_CC ?= arm-none-eabi-gcc
ARM_FLAGS = -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -DQUADADRC_FLOAT=1 -Wdouble-promotion -fsingle-precision-constant

.PHONY: all lib test arm float mcu mcu-run mcu-report mcu-suites clean
all: lib

lib: $(BUILD)/libquadadrc.a

# the data-parallel batch: -O3 vectorises its lane loops; no errno and no FP traps let the
# compiler if-convert and vectorise them (values are unchanged: no -ffast-math)
$(BUILD)/obj/sim_batch.o: CFLAGS += -O3 -fno-math-errno -fno-trapping-math

$(BUILD)/obj/%.o: src/%.c $(wildcard include/quadadrc/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(WARN) $(CFLAGS) $(INC) -c $< -o $@

$(BUILD)/libquadadrc.a: $(OBJS)
	@rm -f $@
	ar rcs $@ $^

$(BUILD)/tests/%: tests/%.c tests/qa_test.h $(BUILD)/libquadadrc.a
	@mkdir -p $(dir $@)
	$(CC) $(WARN) $(CFLAGS) $(INC) -Itests $< $(BUILD)/libquadadrc.a -lm -o $@

# run every C unit test; each prints its checks and exits non-zero on failure
test: $(TESTS)
	@set -e; for t in $(TESTS); do echo "== $$t"; ./$$t; done

# the single-precision host build: every module compiles and every C unit test runs
float:
	$(MAKE) BUILD=build-float CFLAGS="-O2 -DQUADADRC_FLOAT=1" test

# compile every module for a Cortex-M4F in single precision (with per-function stack
# usage, .su files beside the objects, for the resource report)
# sim_batch.c (the host's data-parallel batch) is not part of the embedded build
ARM_OBJS = $(patsubst src/%.c,$(BUILD)/arm/%.o,$(filter-out src/sim_batch.c,$(SRCS)))
arm: $(ARM_OBJS)

$(BUILD)/arm/%.o: src/%.c $(wildcard include/quadadrc/*.h)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(WARN) -O2 $(ARM_FLAGS) -ffunction-sections -fstack-usage $(INC) -c $< -o $@

# ---- the Cortex-M4F test image (QEMU mps2-an386, newlib + semihosting), see mcu/
# PYTHON: an interpreter with quadadrc installed (generates the paper configuration).
PYTHON ?= ../.venv/bin/python
QEMU ?= qemu-system-arm
MCU = $(BUILD)/mcu
# the C test suites the image runs: all of them but the host-only batch's
SUITES = $(patsubst tests/%.c,%,$(filter-out tests/test_sim_batch.c,$(sort $(wildcard tests/test_*.c))))
FW = ../examples/firmware
MCU_CFLAGS = $(WARN) -O2 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -DQUADADRC_FLOAT=1 \
  -ffunction-sections -fdata-sections $(INC)
# the tests compute their oracles in double (software on the M4F), so no
# -fsingle-precision-constant and no -Wdouble-promotion there
MCU_TEST_OBJS = $(patsubst %,$(MCU)/%.o,$(SUITES))
MCU_OBJS = $(MCU)/startup.o $(MCU)/mcu_main.o $(MCU)/qa_fw_task.o $(MCU_TEST_OBJS)
QEMU_FLAGS = -M mps2-an386 -cpu cortex-m4 -nographic -monitor none -serial none \
  -semihosting-config enable=on,target=native -icount shift=0

$(MCU)/paper_config.h: mcu/gen_config.py ../scenarios/paper-sim.toml $(wildcard include/quadadrc/*.h) $(wildcard ../src/quadadrc/*.py)
	@mkdir -p $(dir $@)
	$(PYTHON) mcu/gen_config.py ../scenarios/paper-sim.toml 5 > $@.tmp && mv $@.tmp $@

$(MCU)/test_%.o: tests/test_%.c tests/qa_test.h $(wildcard include/quadadrc/*.h)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(MCU_CFLAGS) -Itests -Dmain=test_$*_main -c $< -o $@

$(MCU)/qa_fw_task.o: $(FW)/qa_fw_task.c $(FW)/qa_fw_task.h $(wildcard include/quadadrc/*.h)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(MCU_CFLAGS) -Wdouble-promotion -fsingle-precision-constant -fstack-usage -c $< -o $@

$(MCU)/mcu_main.o: mcu/mcu_main.c $(MCU)/paper_config.h $(FW)/qa_fw_task.h $(wildcard include/quadadrc/*.h)
	$(ARM_CC) $(MCU_CFLAGS) -Wdouble-promotion -I$(MCU) -I$(FW) '-DQA_SUITES=$(foreach s,$(SUITES),X($(s)))' -c $< -o $@

$(MCU)/startup.o: mcu/startup.c
	@mkdir -p $(dir $@)
	$(ARM_CC) $(MCU_CFLAGS) -c $< -o $@

$(MCU)/libquadadrc-m4f.a: $(ARM_OBJS)
	@rm -f $@
	$(ARM_CC:gcc=ar) rcs $@ $^

$(MCU)/quadadrc-m4f.elf: $(MCU_OBJS) $(MCU)/libquadadrc-m4f.a mcu/mps2_an386.ld
	$(ARM_CC) -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 --specs=rdimon.specs -nostartfiles \
	  -T mcu/mps2_an386.ld -Wl,--gc-sections -Wl,-Map=$(MCU)/quadadrc-m4f.map \
	  $(MCU_OBJS) $(MCU)/libquadadrc-m4f.a -lm -o $@

mcu: $(MCU)/quadadrc-m4f.elf

# run the image under QEMU: the C unit tests in single precision, the paper closed loop
# and the firmware example; the output is what tests/test_mcu_qemu.py compares
$(MCU)/qemu.out: $(MCU)/quadadrc-m4f.elf
	@command -v $(QEMU) >/dev/null 2>&1 || { echo "$(QEMU) not found: install qemu-system-arm"; exit 1; }
	@echo "$(QEMU) $(QEMU_FLAGS) -kernel $<"; \
	  timeout 300 $(QEMU) $(QEMU_FLAGS) -kernel $< > $@.tmp; rc=$$?; \
	  grep -E '^(SUITE|PAPER |FW_|CALIB|RESULT|[^RF ].*checks)' $@.tmp || true; \
	  if [ $$rc -ne 0 ] || ! tail -n 1 $@.tmp | grep -q '^RESULT PASS'; then \
	    echo "QEMU run failed (exit $$rc); output kept in $@.tmp"; exit 1; fi
	mv $@.tmp $@

mcu-run: $(MCU)/qemu.out

# code size, static RAM, worst stack depth and instructions per step (mcu/resources.py)
mcu-report: $(MCU)/qemu.out
	$(PYTHON) mcu/resources.py --build $(BUILD) --objdump $(ARM_CC:gcc=objdump) --size $(ARM_CC:gcc=size)

clean:
	rm -rf build build-float

# the suite list, for tests/test_mcu_qemu.py (one source of truth)
mcu-suites:
	@echo $(SUITES)
