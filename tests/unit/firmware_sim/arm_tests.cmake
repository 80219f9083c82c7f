# firmware_sim arm tests
