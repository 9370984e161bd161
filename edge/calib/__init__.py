"""Hand-eye calibration (camera fixed above the table, 3-axis Cartesian robot) and the accuracy test.

handeye: the pure fit (Kabsch + RANSAC, degeneracy checks, CalibrationError codes);
marker: checkerboard detection and lifting; render/synthetic: simulated captures;
positions: robot positions from a file or the MCU link; calibrate_cmd / accuracy_cmd: the commands.
See docs/CALIBRATION.md for the procedure and the marker offset.
"""
