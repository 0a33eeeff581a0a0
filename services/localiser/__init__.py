"""Localiser: Monte Carlo localisation of the robot on the site's 2D grid map.

Algorithm modules (no bus, no zenoh):

- `motion`      odometry motion model (differential drive, alpha1..4 noise), vectorised
- `field`       likelihood-field measurement model on a `GridMap`
- `beams`       RangeScan dict -> subsampled beams in the robot frame
- `sampling`    KLD particle count, low-variance resampling, effective sample size
- `estimate`    weighted pose statistics (circular heading), best cluster, confidence
- `scanfit`     sweep buffer and the scan-fit proposal used for global localisation / recovery
- `mcl`         the filter (`Localiser`): global, hint, tracking, lost, recovery; PoseEstimate
- `odombuf`     odometry poses by time (interpolation at a scan stamp), carrying a pose forward

The service (`main`, `python -m services.localiser serve`) wraps the filter on the bus. Its
evaluations (offline logs, synthetic maps, the full simulator) are in `evaluation/localiser/`.
"""
