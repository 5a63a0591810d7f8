"""The physics simulator (paper sections 3-5).

``vehicle`` builds the MuJoCo car from a preset (``presets``); ``ground`` the road under the path
and the tyres' penetration; ``reference`` resamples the input on the control clock and derives the
front-axle path; ``leadin`` is the fig. 4 hypothetical start; ``servo`` the PD servo (eq. 1, 2),
``stanley`` the baseline, ``actuation`` what both share (feed-forward, limits, standstill hold);
``feasibility`` finds stretches beyond the car; ``simulation`` runs the loop and ``metrics``
scores it; ``stage`` is the pipeline stage, ``bench`` its benchmark, ``synthetic`` test drives.
"""
