# quadadrc numeric core: static library, C unit tests, and the Cortex-M4F compile check.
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

.PHONY: all lib test arm float clean
all: lib

lib: $(BUILD)/libquadadrc.a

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

# the single-precision host build: every module compiles and the tests still run
float:
	$(MAKE) BUILD=build-float CFLAGS="-O2 -DQUADADRC_FLOAT=1" lib

# compile (not link) every module for a Cortex-M4F in single precision
arm:
	@mkdir -p $(BUILD)/arm
	@set -e; for f in $(SRCS); do \
	  echo "arm-none-eabi-gcc $$f"; \
	  $(ARM_CC) $(WARN) -O2 $(ARM_FLAGS) $(INC) -c $$f -o $(BUILD)/arm/$$(basename $$f .c).o; \
	done

clean:
	rm -rf build build-float
