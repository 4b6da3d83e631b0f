"""wam.datagen: simulators that produce episodes of scoops.

``minslope`` (the fast height-field simulator and its gym environment), ``mpm`` (Newton implicit MPM),
``field_sim`` (simulated loader sensor logs). Import the subpackage you need; this package imports
nothing heavy.
"""
