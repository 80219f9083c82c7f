# Streamer emulation and the firmware_sim executable.
