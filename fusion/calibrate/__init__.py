"""``fusion calibrate``: a robot file's noise figures measured from a log with ground truth.

The modules: :mod:`~fusion.calibrate.logdata` (the log's true poses, odometry, compass
and landmark readings, range-point cycles), :mod:`~fusion.calibrate.figures` (a measured
figure with its uncertainty; the block bootstrap), :mod:`~fusion.calibrate.odometry`
(the four alphas, the systematic scale and drift), :mod:`~fusion.calibrate.sensors`
(compass and landmarks), :mod:`~fusion.calibrate.rangefix` (the Hough localizer's fix
error), :mod:`~fusion.calibrate.robotfile` (the robot file with a comment per figure),
:mod:`~fusion.calibrate.report` (the plots) and :mod:`~fusion.calibrate.pipeline` (all of
it for one log). docs/calibration.md describes the estimators.
"""
