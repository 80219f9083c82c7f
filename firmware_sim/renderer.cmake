# Stereo endoscope renderer (library needlepick_firmware_renderer) and the synthetic StereoSource.
