# Integration tests: dvrk backend against the standalone firmware_sim over loopback UDP.
