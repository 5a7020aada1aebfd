# C firmware of the satellite (tfr_fw) and its cmocka host tests.
#
#   make            build/tfr_fw        (needs protocol/generated: runs `python -m protocol.codegen` if missing)
#   make test       build and run the cmocka unit tests (libcmocka-dev)
#   make test CFLAGS="-O1 -g -fsanitize=address,undefined"   the same under ASan/UBSan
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

CORE    := vehicle ontime sched_buf estimator bls pd alloc piecewise onboard safe_mode link_mon loop lawicel can_io mav_link keyfile
HAL     := hal_can_slcan hal_udp
CORE_O  := $(CORE:%=$(BUILD)/%.o) $(BUILD)/vehicle_gen.o $(BUILD)/tfr_can.o
HAL_O   := $(HAL:%=$(BUILD)/%.o)
# The on-board GN&C alone as a shared library: the Python-vs-C conformance test drives it with ctypes
# (tests/test_gnc_conformance.py).
GNC     := vehicle bls pd alloc piecewise onboard
GNC_SO  := $(BUILD)/libtfr_gnc.so
TESTS   := test_ontime test_sched_buf test_estimator test_lawicel test_loop test_mav_link
TEST_BIN:= $(TESTS:%=$(BUILD)/tests/%)

.PHONY: all test clean
all: $(BUILD)/tfr_fw $(GNC_SO)

$(GEN)/STAMP: $(ROOT)/protocol/tfr.xml $(ROOT)/protocol/tfr.dbc
	cd $(ROOT) && $(abspath $(PYTHON)) -m protocol.codegen

$(BUILD)/gen/vehicle_gen.c: tools/gen_vehicle.py $(wildcard $(ROOT)/sim_plant/vehicles/*.toml) \
                            $(ROOT)/sim_plant/vehicle.py $(ROOT)/satellite_fw/gnc/estimator.py \
                            $(ROOT)/satellite_fw/gnc/pd.py $(ROOT)/satellite_fw/gnc/allocation.py \
                            $(ROOT)/satellite_fw/gnc/piecewise.py $(ROOT)/satellite_fw/gnc/registry.py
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

$(BUILD)/tests/%: tests/%.c tests/fakes.h $(CORE_O)
	@mkdir -p $(BUILD)/tests
	$(CC) $(CFLAGS) $< $(CORE_O) -o $@ $(LDLIBS) -lcmocka

test: $(TEST_BIN)
	@set -e; for t in $(TEST_BIN); do echo "== $$t"; ./$$t; done

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/*.d $(BUILD)/tests/*.d $(BUILD)/pic/*.d)
