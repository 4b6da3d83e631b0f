"""Credibility checks of the simulated domains against analytic and handbook answers.

:mod:`wam.check.physics` holds the registry, the runner and the table; one module per domain
(:mod:`wam.check.minslope`, :mod:`wam.check.mpm`, :mod:`wam.check.dem`,
:mod:`wam.check.chrono_style`) registers that domain's checks.
"""
