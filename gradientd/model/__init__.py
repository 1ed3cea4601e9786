"""The car: its validated parameters (params), the paper's flat-road model (vehicle) and
the richer driveline (driveline). Imports only gradientd.samples and gradientd.validate."""
