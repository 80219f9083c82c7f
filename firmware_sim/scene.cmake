# Scene model sources of needlepick_firmware_sim.
