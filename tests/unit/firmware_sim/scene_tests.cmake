# firmware_sim scene tests
