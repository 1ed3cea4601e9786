"""A car's calibration from recorded drives: the one entry `car.calibrate_car` (what
`gradientd calibrate` runs), the paper's fits (paper: coastdown, kb, eta), the driveline
(driveline), the accelerometer for method fusion (fusion), what the data did not cover
(coverage), how drives are read (drives) and the calibrated config written (config_text)."""
