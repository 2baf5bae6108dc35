# Dynamixel backend tests: packet layer (pure), bus over an in-memory emulator, and end to end
# over a pseudo-terminal against the servo emulator (in-process and the built binary).
clasp_test(dxl_packet_test SOURCES dxl_packet_test.cc LIBS clasp_dynamixel TIMEOUT 60)
