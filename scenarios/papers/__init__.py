"""The two papers' reproductions, the Cho calibration and the design studies."""
