# Arm: sources of needlepick_firmware_sim (psm_arm, judge, arm config).
target_sources(needlepick_firmware_sim PRIVATE arm_placeholder.cc)
