"""Controllability analysis of thruster-failure cases (thesis sect. 3.3, App. A).

* ``controllability`` - LTI rank and positive-span (unilateral) tests, eq. 3.33;
* ``lie`` - Lie brackets, Philip Hall basis, cached bracket evaluation;
* ``stlc`` - Sussmann's sufficient small-time local controllability test;
* ``model`` - symbolic control-affine 3DOF / 6DOF (Euler angle) models from the vehicle TOML;
* ``analyze`` - both tests for one failure case; ``table`` - thesis Table 3.3 and its extension;
* ``cli`` - the ``tfr-hil analyze ...`` subcommands (registered by ``testbed.cli``).

Nothing is imported here: sympy and scipy.optimize load only when an analysis runs.
"""
