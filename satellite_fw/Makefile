# C firmware of the satellite (tfr_fw) and its cmocka host tests.
#
#   make            build/tfr_fw        (needs protocol/generated: runs `python -m protocol.codegen` if missing)
#   make test       build everything `make` builds, then build and run the cmocka unit tests (libcmocka-dev)
#   make test CFLAGS="-O1 -g -fsanitize=address,undefined"   the same under ASan/UBSan
#   make fuzz       libFuzzer targets build/fuzz/fuzz_* (clang, ASan + UBSan; Debian clang, libfuzzer-14-dev)
#   make fuzz-run   run each target FUZZ_TIME seconds (default 20) on its seed corpus (fuzz/corpus/); a crash fails
#   make asan       build/asan/tfr_fw: the firmware under ASan + UBSan (clang), for the sanitizer HIL run
#   make clean
#
# Vehicle constants are generated from sim_plant/vehicles/*.toml (tools/gen_vehicle.py), never copied.
PYTHON  ?= ../.venv/bin/python
CC      ?= gcc
ROOT    := $(abspath ..)
GEN     := $(ROOT)/protocol/generated
BUILD   := build
CFLAGS  ?= -O2
override CFLAGS += -std=c11 -Wall -Wextra -Werror -D_POSIX_C_SOURCE=200809L -Iinclude -I$(BUILD)/gen \
           -isystem $(GEN)/c -I$(GEN)/can -MMD -MP
LDLIBS  := -lm

CORE    := vehicle ontime sched_buf estimator fdi bls pd alloc piecewise onboard commands safe_mode link_mon loop lawicel can_io mav_link keyfile conn_str
HAL     := hal_can_slcan hal_udp hal_serial hal_link
CORE_O  := $(CORE:%=$(BUILD)/%.o) $(BUILD)/vehicle_gen.o $(BUILD)/tfr_can.o
HAL_O   := $(HAL:%=$(BUILD)/%.o)
# The on-board GN&C alone as a shared library: the Python-vs-C conformance test drives it with ctypes
# (tests/test_gnc_conformance.py).
GNC     := vehicle bls pd alloc piecewise onboard fdi
GNC_SO  := $(BUILD)/libtfr_gnc.so
TESTS   := test_ontime test_sched_buf test_estimator test_lawicel test_loop test_mav_link test_commands test_conn_str
TEST_BIN:= $(TESTS:%=$(BUILD)/tests/%)

.PHONY: all test clean fuzz fuzz-run asan
all: $(BUILD)/tfr_fw $(GNC_SO) $(BUILD)/est_replay

$(GEN)/STAMP: $(ROOT)/protocol/tfr.xml $(ROOT)/protocol/tfr.dbc
	cd $(ROOT) && $(abspath $(PYTHON)) -m protocol.codegen

$(BUILD)/gen/vehicle_gen.c: tools/gen_vehicle.py $(wildcard $(ROOT)/sim_plant/vehicles/*.toml) \
                            $(ROOT)/sim_plant/vehicle.py $(ROOT)/satellite_fw/gnc/estimator.py \
                            $(ROOT)/satellite_fw/gnc/attitude_filter.py \
                            $(ROOT)/satellite_fw/gnc/pd.py $(ROOT)/satellite_fw/gnc/allocation.py \
                            $(ROOT)/satellite_fw/gnc/piecewise.py $(ROOT)/satellite_fw/gnc/registry.py \
                            $(ROOT)/satellite_fw/gnc/fdi.py $(ROOT)/sim_plant/goal.py
	$(PYTHON) tools/gen_vehicle.py $@

$(BUILD)/%.o: src/%.c $(GEN)/STAMP | $(BUILD)/gen/vehicle_gen.c
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/vehicle_gen.o: $(BUILD)/gen/vehicle_gen.c
	$(CC) $(CFLAGS) -c $< -o $@

# cantools output: compiled as generated (it is clean under -Wall -Wextra -Werror).
$(BUILD)/tfr_can.o: $(GEN)/STAMP
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -c $(GEN)/can/tfr_can.c -o $@

$(BUILD)/tfr_fw: $(BUILD)/main.o $(CORE_O) $(HAL_O)
	$(CC) $(CFLAGS) $^ -o $@ $(LDLIBS)

$(BUILD)/pic/%.o: src/%.c $(GEN)/STAMP | $(BUILD)/gen/vehicle_gen.c
	@mkdir -p $(BUILD)/pic
	$(CC) $(CFLAGS) -fPIC -c $< -o $@

$(BUILD)/pic/vehicle_gen.o: $(BUILD)/gen/vehicle_gen.c
	@mkdir -p $(BUILD)/pic
	$(CC) $(CFLAGS) -fPIC -c $< -o $@

$(GNC_SO): $(GNC:%=$(BUILD)/pic/%.o) $(BUILD)/pic/vehicle_gen.o
	$(CC) $(CFLAGS) -shared $^ -o $@ $(LDLIBS)

# the estimator on recorded inputs (tests/test_estimator_filters.py holds it to the Python reference)
$(BUILD)/est_replay: tools/est_replay.c $(CORE_O)
	$(CC) $(CFLAGS) $< $(CORE_O) -o $@ $(LDLIBS)

$(BUILD)/tests/%: tests/%.c tests/fakes.h $(CORE_O)
	@mkdir -p $(BUILD)/tests
	$(CC) $(CFLAGS) $< $(CORE_O) -o $@ $(LDLIBS) -lcmocka

test: all $(TEST_BIN)
	@set -e; for t in $(TEST_BIN); do echo "== $$t"; ./$$t; done

clean:
	rm -rf $(BUILD)

# ---------------------------------------------------------------- sanitizers: libFuzzer targets, ASan firmware
# Every object is rebuilt with clang under its own folder (the fuzzers need coverage instrumentation).
# UBSan does not recover: a report aborts, so libFuzzer records the input as a crash.
SAN_CC    ?= clang
SAN       := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
SAN_FLAGS := -std=c11 -Wall -Wextra -Werror -D_POSIX_C_SOURCE=200809L -Iinclude -I$(BUILD)/gen \
             -isystem $(GEN)/c -I$(GEN)/can -g -O1 $(SAN) -MMD -MP
FUZZ_TARGETS := fuzz_mav_link fuzz_lawicel fuzz_can_rx fuzz_sched_buf
FUZZ_BIN  := $(FUZZ_TARGETS:%=$(BUILD)/fuzz/%)
FUZZ_OBJ  := $(CORE:%=$(BUILD)/fuzz/obj/%.o) $(BUILD)/fuzz/obj/vehicle_gen.o $(BUILD)/fuzz/obj/tfr_can.o
ASAN_OBJ  := $(CORE:%=$(BUILD)/asan/obj/%.o) $(BUILD)/asan/obj/vehicle_gen.o $(BUILD)/asan/obj/tfr_can.o \
             $(HAL:%=$(BUILD)/asan/obj/%.o) $(BUILD)/asan/obj/main.o
FUZZ_COV  := -fsanitize=fuzzer-no-link -fsanitize-coverage-ignorelist=fuzz/coverage_ignore.txt
FUZZ_TIME ?= 20
FUZZ_MAX_LEN ?= 1024

$(BUILD)/fuzz/obj/%.o: src/%.c $(GEN)/STAMP fuzz/coverage_ignore.txt | $(BUILD)/gen/vehicle_gen.c
	@mkdir -p $(@D)
	$(SAN_CC) $(SAN_FLAGS) $(FUZZ_COV) -c $< -o $@
$(BUILD)/fuzz/obj/vehicle_gen.o: $(BUILD)/gen/vehicle_gen.c fuzz/coverage_ignore.txt
	@mkdir -p $(@D)
	$(SAN_CC) $(SAN_FLAGS) $(FUZZ_COV) -c $< -o $@
$(BUILD)/fuzz/obj/tfr_can.o: $(GEN)/STAMP fuzz/coverage_ignore.txt
	@mkdir -p $(@D)
	$(SAN_CC) $(SAN_FLAGS) $(FUZZ_COV) -c $(GEN)/can/tfr_can.c -o $@
$(BUILD)/fuzz/%: fuzz/%.c fuzz/fuzz_input.h fuzz/coverage_ignore.txt $(FUZZ_OBJ)
	$(SAN_CC) $(SAN_FLAGS) -fsanitize=fuzzer -fsanitize-coverage-ignorelist=fuzz/coverage_ignore.txt $< $(FUZZ_OBJ) \
	  -o $@ -lm

fuzz: $(FUZZ_BIN)

# New inputs go to build/fuzz/corpus/<target>; the committed seeds (fuzz/corpus/<target>) are only read.
fuzz-run: $(FUZZ_BIN)
	@set -e; for t in $(FUZZ_TARGETS); do \
	  d=$(BUILD)/fuzz/run; mkdir -p $(BUILD)/fuzz/corpus/$$t $$d; echo "== $$t ($(FUZZ_TIME) s)"; rc=0; \
	  $(BUILD)/fuzz/$$t -max_total_time=$(FUZZ_TIME) -max_len=$(FUZZ_MAX_LEN) -print_final_stats=1 -artifact_prefix=$$d/$$t- \
	    $(BUILD)/fuzz/corpus/$$t fuzz/corpus/$$t > $$d/$$t.log 2>&1 || rc=$$?; \
	  grep -E '^#[0-9]+[[:space:]]+DONE|^stat::number_of_executed_units' $$d/$$t.log || true; \
	  if [ $$rc -ne 0 ]; then tail -n 40 $$d/$$t.log; echo "fuzz-run: $$t failed (rc $$rc; input: $$d/$$t-*)"; exit 1; fi; \
	done

$(BUILD)/asan/obj/%.o: src/%.c $(GEN)/STAMP | $(BUILD)/gen/vehicle_gen.c
	@mkdir -p $(@D)
	$(SAN_CC) $(SAN_FLAGS) -c $< -o $@
$(BUILD)/asan/obj/vehicle_gen.o: $(BUILD)/gen/vehicle_gen.c
	@mkdir -p $(@D)
	$(SAN_CC) $(SAN_FLAGS) -c $< -o $@
$(BUILD)/asan/obj/tfr_can.o: $(GEN)/STAMP
	@mkdir -p $(@D)
	$(SAN_CC) $(SAN_FLAGS) -c $(GEN)/can/tfr_can.c -o $@
$(BUILD)/asan/tfr_fw: $(ASAN_OBJ)
	$(SAN_CC) $(SAN_FLAGS) $^ -o $@ -lm

asan: $(BUILD)/asan/tfr_fw

-include $(wildcard $(BUILD)/*.d $(BUILD)/tests/*.d $(BUILD)/pic/*.d $(BUILD)/fuzz/*.d $(BUILD)/fuzz/obj/*.d $(BUILD)/asan/obj/*.d)
