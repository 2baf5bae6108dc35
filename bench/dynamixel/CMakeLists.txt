# Control-cycle latency of the Dynamixel backend over the emulated pty bus, against the
# bus's theoretical minimum at 1 Mbps.
clasp_bench(dxl_cycle_bench SOURCES dxl_cycle_bench.cc LIBS clasp_dxl_emulator_core)
