"""Crowds at the crossing: several pedestrians from both kerbs, traffic in every lane.

:mod:`~vpi_marl.crowd.scenario` lays out the road and draws each episode,
:mod:`~vpi_marl.crowd.pedestrians` is the lane-by-lane social force pedestrian,
:mod:`~vpi_marl.crowd.vehicles` gives every vehicle its one-on-one view of the crowd, and
:mod:`~vpi_marl.crowd.engine` steps B episodes at once. The PettingZoo env is
:mod:`vpi_marl.crowd_crossing_v0`.
"""
