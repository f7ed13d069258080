# PHD in plain C++ — build. See README.md.
#
#   make              build the library and every program (into the repository root)
#   make test         build and run the Catch2 suite
#   make bench        build and run the benchmarks (figures on stdout; with OpenMPI also training over MPI)
#   make OMP=0        without OpenMP            make DEBUG=1   -O0 -g, ASan + UBSan
#   make NATIVE=1     -march=native (opt-in; default binaries run on any x86-64)
#   make cross-test   the suite cross-built for aarch64, run under qemu-aarch64
#   make fuzz         libFuzzer targets for every reader (clang), each run FUZZ_SECONDS
#   make MPI=1        phd_train over MPI (Debian: libopenmpi-dev openmpi-bin) in build/<config>-mpi/
#                     (build/release-mpi/phd_train; run it with mpirun); the default build has no MPI
#   CI=1 (or CI=true) turns warnings into errors.
#
# Objects go to build/<config>/, so configurations never mix.

OMP ?= 1
MPI ?= 0
DEBUG ?= 0
NATIVE ?= 0
STATIC ?= 0
AR ?= ar

CONFIG := release
ifeq ($(DEBUG),1)
CONFIG := debug
endif
ifeq ($(OMP),0)
CONFIG := $(CONFIG)-noomp
endif
ifeq ($(NATIVE),1)
CONFIG := $(CONFIG)-native
endif
ifeq ($(MPI),1)
CONFIG := $(CONFIG)-mpi
endif
BUILD ?= build/$(CONFIG)

CPPFLAGS := -I. -isystem /usr/include/eigen3 -isystem /usr/include/stb -DEIGEN_DONT_PARALLELIZE -MMD -MP
CXXFLAGS := -std=c++17 -Wall -Wextra -fopenmp-simd
LDFLAGS :=
LDLIBS := -lm

ifeq ($(DEBUG),1)
# Undefined behaviour stops the run (the default only printed it, and the tests passed).
CXXFLAGS += -O0 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined
LDFLAGS += -fsanitize=address,undefined -fno-sanitize-recover=undefined
else
CXXFLAGS += -O2 -g0
endif
ifeq ($(OMP),1)
CXXFLAGS += -fopenmp
LDFLAGS += -fopenmp
else
CXXFLAGS += -Wno-unknown-pragmas
endif
ifeq ($(NATIVE),1)
CXXFLAGS += -march=native
endif
ifeq ($(STATIC),1)
LDFLAGS += -static
endif
ifneq ($(CI),)
CXXFLAGS += -Werror
endif
# MPI=1: OpenMPI's flags (as its mpicxx wrapper would add them; its headers as system
# headers) and PHD_MPI for phd/train/distributed.cpp alone (the one file that includes mpi.h);
# only phd_train is built, into the build folder.
MPICXX ?= mpicxx
ifeq ($(MPI),1)
MPI_COMPILE := $(shell $(MPICXX) --showme:compile 2>/dev/null)
ifeq ($(MPI_COMPILE),)
$(error MPI=1 needs OpenMPI's $(MPICXX): apt-get install libopenmpi-dev openmpi-bin)
endif
$(BUILD)/phd/train/distributed.o: CPPFLAGS += -DPHD_MPI $(patsubst -I%,-isystem %,$(MPI_COMPILE))
LDLIBS += $(shell $(MPICXX) --showme:link)
endif

# Every .cpp below these folders, in the include order nn -> optim -> smpl -> phd -> eval
# (a folder includes only those before it: .ci/check_layout enforces it).
LIB_DIRS := nn optim smpl phd eval
LIB_SRCS := $(sort $(shell find $(LIB_DIRS) -name '*.cpp'))
LIB_OBJS := $(LIB_SRCS:%.cpp=$(BUILD)/%.o)
LIB := $(BUILD)/libphd.a

# tools/app/: the programs' logic (argument parsing, the runs, the writers), linked into the
# programs and into the tests.
APP_SRCS := $(sort $(wildcard tools/app/*.cpp))
APP_OBJS := $(APP_SRCS:%.cpp=$(BUILD)/%.o)
APP_LIB := $(BUILD)/libphd_app.a

# Each tools/phd_<name>.cpp is a program, built as ./phd_<name>.
PROGRAM_SRCS := $(wildcard tools/phd_*.cpp)
PROGRAMS := $(patsubst tools/%.cpp,%,$(PROGRAM_SRCS))

TEST_SRCS := $(sort $(wildcard tests/*.cpp $(addsuffix /*.cpp,$(addprefix tests/,nn optim smpl phd eval tools))))
TEST_OBJS := $(TEST_SRCS:%.cpp=$(BUILD)/%.o)
TEST_BIN := $(BUILD)/phd_tests

BENCH_SRCS := $(wildcard tests/bench/*.cpp)
BENCH_OBJS := $(BENCH_SRCS:%.cpp=$(BUILD)/%.o)
BENCH_BIN := $(BUILD)/phd_bench

.PHONY: all test bench cross-test fuzz clean
.SECONDARY:
ifeq ($(MPI),1)
all: $(BUILD)/phd_train
else
all: $(LIB) $(APP_LIB) $(PROGRAMS) $(TEST_BIN)
endif

$(BUILD)/%.o: %.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CPPFLAGS) $(CXXFLAGS) -c $< -o $@

# The kernels' branch-free selects (clamps in exp_array) are if-converted and vectorised
# only when the compiler may assume floating-point traps are off; it changes no result.
$(BUILD)/nn/kernels.o: CXXFLAGS += -fno-trapping-math

# The SIMD kernels' rounding is part of their contract (the 512-bit GEMM kernel gives the
# 256-bit one's bits; the exp and GELU lanes follow the portable loops' order): every
# multiply and add as written, none fused by the compiler into an FMA it chose.
$(BUILD)/nn/simd_avx2.o: CXXFLAGS += -ffp-contract=off

# stb_image 2.27 (Debian's libstb-dev) shifts by more than 31 bits and overflows an int
# on some malformed JPEGs (fixed upstream in 2.28; tests/nn/test_fuzz_regressions.cpp holds
# such a file): harmless on the CPUs we build for (garbage pixels, no memory error), and not
# ours to fix, so those two checks are off for the translation unit that compiles stb.
STB_NO_UBSAN := -fno-sanitize=shift,signed-integer-overflow
ifeq ($(DEBUG),1)
$(BUILD)/nn/io/stb_impl.o: CXXFLAGS += $(STB_NO_UBSAN)
endif

$(LIB): $(LIB_OBJS)
	@mkdir -p $(dir $@)
	rm -f $@
	$(AR) rcs $@ $^

$(APP_LIB): $(APP_OBJS)
	@mkdir -p $(dir $@)
	rm -f $@
	$(AR) rcs $@ $^

phd_%: $(BUILD)/tools/phd_%.o $(APP_LIB) $(LIB)
	$(CXX) $(LDFLAGS) $^ $(LDLIBS) -o $@

$(BUILD)/phd_train: $(BUILD)/tools/phd_train.o $(APP_LIB) $(LIB)
	$(CXX) $(LDFLAGS) $^ $(LDLIBS) -o $@

$(TEST_BIN): $(TEST_OBJS) $(APP_LIB) $(LIB)
	$(CXX) $(LDFLAGS) $^ $(LDLIBS) -o $@

$(BENCH_BIN): $(BENCH_OBJS) $(APP_LIB) $(LIB)
	$(CXX) $(LDFLAGS) $^ $(LDLIBS) -o $@

# TEST_ARGS passes Catch2 options, e.g. make test TEST_ARGS='"[nn]"'.
test: $(TEST_BIN)
	$(TEST_BIN) $(TEST_ARGS)

# BENCH_ARGS=mpi: only the training throughput over MPI (tests/mpi/bench.sh, which builds
# MPI=1 and skips with a message without OpenMPI); it also runs without BENCH_ARGS and with all.
bench: $(BENCH_BIN)
	@if [ "$(BENCH_ARGS)" != mpi ]; then $(BENCH_BIN) $(BENCH_ARGS); fi
	@case " $(BENCH_ARGS) " in "  "|*" mpi "*|*" all "*) tests/mpi/bench.sh;; esac

CROSS_CXX := aarch64-linux-gnu-g++
cross-test:
	@command -v $(CROSS_CXX) >/dev/null 2>&1 || { echo "cross-test needs the aarch64 cross compiler: apt-get install g++-aarch64-linux-gnu"; exit 1; }
	@command -v qemu-aarch64 >/dev/null 2>&1 || { echo "cross-test needs qemu-aarch64: apt-get install qemu-user"; exit 1; }
	$(MAKE) CXX=$(CROSS_CXX) AR=aarch64-linux-gnu-ar STATIC=1 BUILD=build/aarch64 build/aarch64/phd_tests
	qemu-aarch64 build/aarch64/phd_tests $(TEST_ARGS)

# Fuzzing: clang with libFuzzer, ASan and UBSan; the library without OpenMP. Each target
# runs FUZZ_SECONDS on a working corpus under build/fuzz/corpus, seeded from tests/fuzz/corpus.
# The make fails when any target finds something: a non-zero exit of the fuzzer or a new
# crash / leak / timeout / oom artifact (build/fuzz/crash-TARGET-*); each target's full
# output is kept in build/fuzz/fuzz-TARGET.log.
FUZZ_CXX ?= clang++
FUZZ_SECONDS ?= 60
FUZZ_BUILD := build/fuzz
FUZZ_FLAGS := -std=c++17 -g -O1 -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined -Wno-unknown-pragmas
FUZZ_TARGETS := $(patsubst tests/fuzz/fuzz_%.cpp,%,$(wildcard tests/fuzz/fuzz_*.cpp))
FUZZ_LIB_OBJS := $(LIB_SRCS:%.cpp=$(FUZZ_BUILD)/%.o) $(APP_SRCS:%.cpp=$(FUZZ_BUILD)/%.o)
$(FUZZ_BUILD)/%.o: %.cpp
	@mkdir -p $(dir $@)
	$(FUZZ_CXX) $(CPPFLAGS) $(FUZZ_FLAGS) -fsanitize=fuzzer-no-link $(if $(filter nn/io/stb_impl.cpp,$<),$(STB_NO_UBSAN)) -c $< -o $@
$(FUZZ_BUILD)/libphd.a: $(FUZZ_LIB_OBJS)
	rm -f $@ && $(AR) rcs $@ $^
$(FUZZ_BUILD)/fuzz_%: tests/fuzz/fuzz_%.cpp tests/fuzz/fuzz.h $(FUZZ_BUILD)/libphd.a
	$(FUZZ_CXX) $(CPPFLAGS) $(FUZZ_FLAGS) -fsanitize=fuzzer $< $(FUZZ_BUILD)/libphd.a -o $@
fuzz: $(FUZZ_TARGETS:%=$(FUZZ_BUILD)/fuzz_%)
	@command -v $(FUZZ_CXX) >/dev/null 2>&1 || { echo "fuzz needs clang: apt-get install clang"; exit 1; }
	@failed=""; for t in $(FUZZ_TARGETS); do \
	  mkdir -p $(FUZZ_BUILD)/corpus/$$t tests/fuzz/corpus/$$t; \
	  echo "=== fuzz $$t ($(FUZZ_SECONDS) s)"; \
	  touch $(FUZZ_BUILD)/start-$$t; \
	  $(FUZZ_BUILD)/fuzz_$$t -max_total_time=$(FUZZ_SECONDS) -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
	    -artifact_prefix=$(FUZZ_BUILD)/crash-$$t- $(FUZZ_BUILD)/corpus/$$t tests/fuzz/corpus/$$t > $(FUZZ_BUILD)/fuzz-$$t.log 2>&1; \
	  status=$$?; \
	  grep -E "stat::number_of_executed_units|stat::new_units_added|ERROR|SUMMARY|Done" $(FUZZ_BUILD)/fuzz-$$t.log; \
	  found=$$(find $(FUZZ_BUILD) -maxdepth 1 -name "crash-$$t-*" ! -name "*slow-unit-*" -newer $(FUZZ_BUILD)/start-$$t); \
	  if [ $$status -ne 0 ] || [ -n "$$found" ]; then \
	    echo "*** fuzz $$t: finding (exit status $$status) $$found; log: $(FUZZ_BUILD)/fuzz-$$t.log"; failed="$$failed $$t"; \
	  fi; \
	done; \
	if [ -n "$$failed" ]; then echo "fuzz: findings in:$$failed"; exit 1; fi

clean:
	rm -rf build $(PROGRAMS)

-include $(LIB_OBJS:.o=.d) $(APP_OBJS:.o=.d) $(TEST_OBJS:.o=.d) $(BENCH_OBJS:.o=.d) $(PROGRAM_SRCS:%.cpp=$(BUILD)/%.d)
